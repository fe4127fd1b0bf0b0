"""Suite-wide settings: hypothesis runs derandomized, so every run (and CI) tries the same examples.

Set ``HYPOTHESIS_PROFILE=explore`` to let hypothesis draw new examples (and keep its database) while working
on a property; a failure it finds is then pinned with ``@example`` so the deterministic runs keep it.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("deterministic", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))
