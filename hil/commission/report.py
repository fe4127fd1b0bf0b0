"""The report folder of a guided test or a twin check: ``summary.json``, ``summary.txt``, ``samples.npz``, PNG plots.

Files are written under a temporary name and renamed, so a folder never holds a half-written file. Plots are
drawn with matplotlib's Agg backend (no display needed).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_overlay", "write_json", "write_report"]


def _atomic(path: Path, write: Callable[[Path], None]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return _clean(value.item())
    return value


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    _atomic(path, lambda p: p.write_text(json.dumps(_clean(dict(data)), indent=2) + "\n", encoding="utf-8"))


def _savefig(fig: Any, path: Path) -> None:
    def save(p: Path) -> None:
        with open(p, "wb") as stream:
            fig.savefig(stream, format="png", dpi=110)

    _atomic(path, save)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_overlay(path: Path, title: str, series: Mapping[str, Mapping[str, np.ndarray]], channels: tuple[tuple[str, str, float], ...]) -> None:
    """One subplot per channel (key, label, scale); one line per named series (e.g. machine, twin, refit)."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(channels), 1, figsize=(8, 2.4 * len(channels)), sharex=True, squeeze=False)
    for ax, (key, label, scale) in zip(axes[:, 0], channels):
        for name, data in series.items():
            if key in data and "t_s" in data:
                ax.plot(data["t_s"] * 1e3, data[key] * scale, label=name, lw=1.0, drawstyle="steps-post")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("time since the first SYNC (ms)")
    if len(series) > 1:
        axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    _savefig(fig, path)
    plt.close(fig)


_CHANNELS = {
    "current-step": (("current_a", "current 0x6078 (A)", 1.0), ("demand", "set value (mA)", 1.0), ("velocity_rad_s", "speed (rpm)", 60 / (2 * math.pi))),
    "velocity-step": (("velocity_rad_s", "speed 0x606C (rpm)", 60 / (2 * math.pi)), ("current_a", "current 0x6078 (A)", 1.0)),
    "sweep": (("position_rad", "position (rad, motor)", 1.0), ("velocity_rad_s", "speed (rpm)", 60 / (2 * math.pi)), ("current_a", "current (A)", 1.0)),
    "heartbeat-loss": (("velocity_rad_s", "speed (rpm)", 60 / (2 * math.pi)), ("statusword", "statusword", 1.0), ("current_a", "current (A)", 1.0)),
}


def write_report(result: Any, out: str | Path) -> Path:
    """Write a :class:`~hil.commission.guided.TestResult` to the folder ``out`` (created); returns it."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / "summary.json", result.summary())
    _atomic(folder / "summary.txt", lambda p: p.write_text(result.text() + "\n", encoding="utf-8"))
    arrays: dict[str, np.ndarray] = {}
    for node_id, samples in result.samples.items():
        arrays.update(samples.as_dict(f"node{node_id}_"))

    def save_npz(p: Path) -> None:
        with open(p, "wb") as stream:
            np.savez(stream, **arrays)

    _atomic(folder / "samples.npz", save_npz)
    channels = _CHANNELS.get(result.name, _CHANNELS["velocity-step"])
    series = {f"node {n}": s.as_dict() for n, s in result.samples.items()}
    if series:
        plot_overlay(folder / f"{result.name}.png", f"{result.name}: {result.stopped}", series, channels)
    return folder
