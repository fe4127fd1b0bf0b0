"""Shared helpers of the benchmark scripts: the import path, medians, and the final RESULT line."""

from __future__ import annotations

import platform
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # the scripts run as `python bench/NAME.py` from a checkout
    sys.path.insert(0, str(ROOT))


def median(values: Sequence[float]) -> float:
    """The median of the repeats (the figure quoted; the machine is shared, so means are noisy)."""
    return float(statistics.median(values))


def fmt(value: float) -> str:
    """A figure for the RESULT line: 4 significant digits, no spaces."""
    return f"{value:.4g}"


def result_line(name: str, **figures: object) -> str:
    """``RESULT name=<name> key=value ...``: the last line a benchmark prints, for scripts to parse."""
    parts = [f"name={name}"]
    for key, value in figures.items():
        text = fmt(value) if isinstance(value, float) else str(value)
        if any(c.isspace() for c in text):
            raise ValueError(f"RESULT value of {key!r} has whitespace: {text!r}")
        parts.append(f"{key}={text}")
    return "RESULT " + " ".join(parts)


def machine() -> str:
    """One line describing the interpreter and the machine."""
    return f"python {platform.python_version()} on {platform.machine()}, {platform.system()} {platform.release()}"
