"""Report how many frames the robustness tests fed to drives (the CI budget is at least 1e5 a run)."""

from __future__ import annotations

from typing import Any

from .harness import FRAMES_FED


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if FRAMES_FED[0]:
        terminalreporter.write_line(f"robustness: {FRAMES_FED[0]} frames fed to drives")
