"""The report folder of a run: summary, time series, CAN trace, the scenario as run, and PNG plots.

Files written by :func:`write_report` into ``OUT``:

- ``summary.txt`` (what the command prints) and ``summary.json`` (the same, machine-readable: metrics,
  checks, bus statistics, the error if the run ended on a fault);
- ``timeseries.npz`` (every array of the run, named as in :class:`~hil.scenario.run.RunResult` and
  :class:`~hil.host.controller.ControllerRecord`) and ``timeseries.csv`` (one row per SYNC cycle);
- ``trace.log`` / ``trace.asc`` (the formats of ``bus.trace``): the CAN trace in bus order, stamped in
  simulated time, written with python-can's writers (``hil.recorder``);
- ``scenario.toml``: the scenario's tables after the command-line overrides;
- ``joints.png``, ``cartesian.png``, ``currents.png``, ``bus_load.png``.

Every file is written to a temporary name and renamed, so a report folder never holds a half-written file;
the summary and the time series are written before the plots, so a failure while plotting loses nothing else.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..recorder import write_trace
from .run import RunResult

__all__ = ["summary_text", "to_toml", "write_report"]

_AXES = ("x", "y", "z")


def summary_text(result: RunResult) -> str:
    """The lines the CLI prints after a run."""
    s = result.scenario
    m = result.metrics
    lines = [
        f"scenario {s.name}: {s.title}",
        f"  {int(m.get('cycles', 0))} cycles of {s.host.period_us} us, simulated {m.get('sim_time_s', 0.0):.3f} s in "
        f"{result.wall_time_s:.1f} s wall (real-time factor {result.real_time_factor:.2f})",
        f"  bus: {result.bus.frames} frames, mean load {100 * result.bus.load:.1f} % "
        f"(peak {100 * m.get('bus_load_peak', 0.0):.1f} % per 10 ms), missing TxPDOs {int(m.get('missing_pdos', 0))}",
    ]
    if "tracking_error_max_m" in m:
        lines.append(
            f"  end effector: final error {m['final_error_m'] * 1e3:.3f} mm, largest {m['tracking_error_max_m'] * 1e3:.2f} mm; "
            f"peak current {m['peak_current_a']:.2f} A, peak voltage {m['peak_voltage_v']:.1f} V"
        )
    if "patient_force_y_peak_n" in m:
        lines.append(
            f"  patient's y force at the motion's frequency: amplitude {m['patient_force_y_amplitude_n']:.4f} N over "
            f"the first period (eq. 95: {m['eq95_bound_n']:.4f} N), {m['patient_force_y_amplitude_run_n']:.4f} N over "
            f"the run; peak {m['patient_force_y_peak_n']:.4f} N"
        )
    for key in ("ise", "iae", "itse", "itae"):
        if f"{key}_1" in m:
            offline = f"offline_{key}_1" in m
            lines.append(
                f"  {key.upper():4} through CAN: " + ", ".join(f"q{j} {m[f'{key}_{j}']:.5g}" for j in (1, 2, 3))
                + ("; offline: " + ", ".join(f"q{j} {m[f'offline_{key}_{j}']:.5g}" for j in (1, 2, 3)) if offline else "")
            )
    for check in result.checks:
        lines.append(f"  [{'PASS' if check.passed else 'FAIL'}] {check.text}")
    if result.error is not None:
        lines.append(f"  run ended on a fault: {result.error}")
    lines.append(f"RESULT {'PASS' if result.passed else 'FAIL'} {s.name}")
    return "\n".join(lines)


def _atomic_write(path: Path, write: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _write_text(path: Path, text: str) -> None:
    _atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


# -- TOML out (the scenario as run) --------------------------------------------------------------------------------


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else ("inf" if value > 0 else "-inf"))
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a valid TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def to_toml(tables: Mapping[str, Any]) -> str:
    """Nested tables of scalars and lists as TOML text (what ``tomllib.loads`` reads back equal)."""
    out: list[str] = []

    def emit(prefix: str, table: Mapping[str, Any]) -> None:
        scalars = [(k, v) for k, v in table.items() if not isinstance(v, Mapping)]
        subtables = [(k, v) for k, v in table.items() if isinstance(v, Mapping)]
        if prefix and (scalars or not subtables):
            out.append(f"[{prefix}]")
        for key, value in scalars:
            out.append(f"{_key(key)} = {_toml_value(value)}")
        if prefix and (scalars or not subtables):
            out.append("")
        for key, value in subtables:
            emit(f"{prefix}.{_key(key)}" if prefix else _key(key), value)

    emit("", tables)
    return "\n".join(out).rstrip() + "\n"


def _key(key: str) -> str:
    return key if key.replace("_", "").replace("-", "").isalnum() else json.dumps(key)


# -- time series -----------------------------------------------------------------------------------------------------


def _arrays(result: RunResult) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {f"host_{k}": v for k, v in result.record.as_dict().items()}
    arrays.update(
        t_s=result.t_s, q_true=result.q_true, qd_true=result.qd_true, x_true=result.x_true, x_reference=result.x_reference,
        drive_current_a=result.drive_current_a, drive_voltage_v=result.drive_voltage_v,
        bus_load=np.asarray(result.bus_load, dtype=float),
    )  # fmt: skip
    if result.patient_force_n is not None:
        arrays["patient_force_n"] = result.patient_force_n
    return arrays


def _csv(result: RunResult) -> str:
    r = result.record
    n = len(result.t_s)
    columns: list[tuple[str, np.ndarray]] = [("t_s", result.t_s)]
    for j in range(3):
        columns.append((f"q{j + 1}", result.q_true[:, j]))
    for j, axis in enumerate(_AXES):
        columns.append((f"{axis}_m", result.x_true[:, j]))
        columns.append((f"{axis}_ref_m", result.x_reference[:, j]))
    for j, node in enumerate(result.scenario.drives.nodes):
        columns.append((f"node{node}_setpoint_ma", r.current_setpoint_ma[:, j]))
        columns.append((f"node{node}_current_a", result.drive_current_a[:, j]))
        columns.append((f"node{node}_voltage_v", result.drive_voltage_v[:, j]))
        columns.append((f"node{node}_statusword", r.statusword[:, j]))
    if result.patient_force_n is not None:
        for j, axis in enumerate(_AXES):
            columns.append((f"patient_f{axis}_n", result.patient_force_n[:, j]))
    # A cell: an integer as its digits, anything else as its float's repr (the shortest that reads back). Each
    # column is made Python numbers once (``tolist``: the same values), not cell by cell.
    cells = [list(map(str if _is_integer(values) else repr, _as_list(values, n))) for _, values in columns]
    short = [name for (name, _), column in zip(columns, cells) if len(column) < n]
    if short:  # a row would silently go missing (zip stops at the shortest column)
        raise ValueError(f"time series columns shorter than t_s ({n} samples): {', '.join(short)}")
    lines = [",".join(name for name, _ in columns)]
    lines.extend(map(",".join, zip(*cells)))
    return "\n".join(lines) + "\n"


def _is_integer(values: Any) -> bool:
    """Whether a column's cells are integers (an integer array: NumPy's integers, Python's once listed)."""
    return isinstance(values, np.ndarray) and values.dtype.kind in "iu"


def _as_list(values: Any, n: int) -> list[Any]:
    """The first ``n`` cells of a column as Python ints (an integer column) or floats (any other)."""
    if isinstance(values, np.ndarray) and values.dtype.kind in "iuf":
        return values[:n].tolist()  # type: ignore[no-any-return]
    return [int(v) if isinstance(v, (np.integer, int)) else float(v) for v in list(values)[:n]]


# -- plots -------------------------------------------------------------------------------------------------------------


def _plots(result: RunResult, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[Path] = []
    t = result.t_s
    s = result.scenario

    def save(fig: Any, name: str) -> None:
        path = out / name
        fig.tight_layout()
        _atomic_write(path, lambda p: fig.savefig(p, dpi=90, format="png"))
        plt.close(fig)
        written.append(path)

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    joint_ref = result.record.reference_position if s.system != "rehab3" else None
    for j, ax in enumerate(axes):
        ax.plot(t, result.q_true[:, j], label="true joint")
        ax.plot(t, result.record.q[:, j], "--", label="host's measurement")
        if joint_ref is not None:
            ax.plot(t, joint_ref[:, j], ":", label="reference")
        ax.set_ylabel(f"joint {j + 1} [{'m' if (s.system == 'rehab3' and j == 2) else 'rad'}]")
        ax.grid(True)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{s.name}: joints")
    save(fig, "joints.png")

    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for j, ax in enumerate(axes[:3]):
        ax.plot(t, result.x_true[:, j], label="end effector")
        ax.plot(t, result.x_reference[:, j], "--", label="reference")
        ax.set_ylabel(f"{_AXES[j]} [m]")
        ax.grid(True)
    axes[0].legend(loc="best", fontsize=8)
    error = np.linalg.norm(result.x_reference - result.x_true, axis=1) if len(t) else np.zeros(0)
    axes[3].semilogy(t, np.maximum(error, 1e-9))
    axes[3].set_ylabel("|error| [m]")
    axes[3].grid(True, which="both")
    axes[3].set_xlabel("t [s]")
    fig.suptitle(f"{s.name}: Cartesian tracking (end effector in task space)")
    save(fig, "cartesian.png")

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for j, node in enumerate(s.drives.nodes):
        (line,) = axes[0].plot(t, result.drive_current_a[:, j], label=f"node {node} actual")
        axes[0].plot(t, result.record.current_setpoint_ma[:, j] * 1e-3, "--", color=line.get_color(), label=f"node {node} set (0x2030)")
        axes[1].plot(t, result.drive_voltage_v[:, j], label=f"node {node}")
    axes[0].set_ylabel("current [A]")
    axes[1].set_ylabel("terminal voltage [V]")
    for ax in axes:
        ax.grid(True)
        ax.legend(loc="best", fontsize=7)
    axes[1].set_xlabel("t [s]")
    fig.suptitle(f"{s.name}: drive currents and voltages")
    save(fig, "currents.png")

    fig, ax = plt.subplots(figsize=(8, 3))
    load = np.asarray(result.bus_load) * 100
    ax.step(np.arange(load.size) * 0.01, load, where="post")
    ax.set_xlabel("simulated time [s] (from power-on)")
    ax.set_ylabel("bus load [%] per 10 ms")
    ax.set_ylim(0, 100)
    ax.grid(True)
    fig.suptitle(f"{s.name}: CAN bus load at {s.bus.bitrate // 1000} kbit/s")
    save(fig, "bus_load.png")
    return written


def write_report(result: RunResult, out: str | os.PathLike[str], *, plots: bool = True) -> list[Path]:
    """Write the report folder (see the module docstring) and return the files written.

    Raises
    ------
    OSError
        If the folder cannot be created or written.
    """
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    text = summary_text(result)
    _write_text(folder / "summary.txt", text + "\n")
    written.append(folder / "summary.txt")
    summary = {
        "scenario": result.scenario.name,
        "title": result.scenario.title,
        "system": result.scenario.system,
        "passed": result.passed,
        "error": result.error,
        "metrics": result.metrics,
        "checks": [
            {"name": c.name, "value": c.value, "bound": c.bound, "passed": c.passed, "text": c.text} for c in result.checks
        ],
        "bus": {
            "frames": result.bus.frames, "load": result.bus.load, "bits": result.bus.bits,
            "stuff_bits": result.bus.stuff_bits, "peak_queue": result.bus.peak_queue,
        },  # fmt: skip
    }
    _write_text(folder / "summary.json", json.dumps(summary, indent=2, sort_keys=True, default=float) + "\n")
    written.append(folder / "summary.json")
    arrays = _arrays(result)
    _atomic_write(folder / "timeseries.npz", lambda p: _savez(p, arrays))
    written.append(folder / "timeseries.npz")
    _write_text(folder / "timeseries.csv", _csv(result))
    written.append(folder / "timeseries.csv")
    for suffix in result.scenario.bus.trace:
        path = folder / f"trace{suffix}"
        write_trace(result.frames, path)  # atomic itself (hil.recorder)
        written.append(path)
    _write_text(folder / "scenario.toml", to_toml(result.scenario.tables))
    written.append(folder / "scenario.toml")
    if plots:
        written.extend(_plots(result, folder))
    return written


def _savez(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    with open(path, "wb") as f:
        np.savez(f, **arrays)
