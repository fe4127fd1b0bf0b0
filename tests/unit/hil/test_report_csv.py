"""The report's time series CSV (hil.scenario.report._csv): each cell as the per-cell rule writes it.

The CSV is written column by column from Python numbers for speed (30 000 rows of some 25 columns in the main
job); this holds it to the rule cell by cell: an integer as its digits, anything else as its float's repr.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from hil.scenario.report import _csv


def _cell(value: Any) -> str:
    if isinstance(value, (np.integer, int)):
        return str(int(value))
    return repr(float(value))


def _oracle(result: Any, columns: list[np.ndarray]) -> str:
    names = _csv(result).splitlines()[0]
    rows = [",".join(_cell(values[k]) for values in columns) for k in range(len(result.t_s))]
    return "\n".join([names, *rows]) + "\n"


def _floats(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    values = rng.standard_normal(shape) * 10.0 ** rng.integers(-12, 12, size=shape)
    flat = values.reshape(-1)
    flat[:6] = [0.0, -0.0, 1e-310, 1.0 / 3.0, np.inf, np.nan]  # a subnormal, a repeating binary fraction
    return values


@pytest.mark.parametrize("patient", [False, True])
def test_the_csv_writes_every_cell_by_the_rule(patient: bool) -> None:
    rng = np.random.default_rng(3)
    n = 257
    record = SimpleNamespace(
        current_setpoint_ma=rng.integers(-10_000, 10_000, size=(n, 3)).astype(np.int32),
        statusword=rng.integers(0, 0x10000, size=(n, 3)).astype(np.uint16),
    )
    result = SimpleNamespace(
        t_s=np.arange(n) * 1e-3,
        q_true=_floats(rng, (n, 3)),
        x_true=_floats(rng, (n, 3)),
        x_reference=_floats(rng, (n, 3)).astype(np.float32),  # another float width: its float's repr
        record=record,
        drive_current_a=_floats(rng, (n, 3)),
        drive_voltage_v=_floats(rng, (n, 3)),
        scenario=SimpleNamespace(drives=SimpleNamespace(nodes=(1, 2, 3))),
        patient_force_n=_floats(rng, (n, 3)) if patient else None,
    )
    columns: list[np.ndarray] = [result.t_s, *result.q_true.T]
    for j in range(3):
        columns += [result.x_true[:, j], result.x_reference[:, j]]
    for j in range(3):
        columns += [record.current_setpoint_ma[:, j], result.drive_current_a[:, j], result.drive_voltage_v[:, j],
                    record.statusword[:, j]]  # fmt: skip
    if patient:
        columns += list(result.patient_force_n.T)
    text = _csv(result)
    assert text == _oracle(result, columns)
    assert len(text.splitlines()) == n + 1
    assert text.splitlines()[1].split(",")[0] == "0.0"


def test_a_column_shorter_than_the_time_base_is_refused() -> None:
    n = 5
    record = SimpleNamespace(current_setpoint_ma=np.zeros((n, 3), dtype=int), statusword=np.zeros((n, 3), dtype=int))
    result = SimpleNamespace(
        t_s=np.arange(n) * 1e-3, q_true=np.zeros((n, 3)), x_true=np.zeros((n, 3)), x_reference=np.zeros((n, 3)),
        record=record, drive_current_a=np.zeros((n - 1, 3)), drive_voltage_v=np.zeros((n, 3)),
        scenario=SimpleNamespace(drives=SimpleNamespace(nodes=(1, 2, 3))), patient_force_n=None,
    )
    with pytest.raises(ValueError, match="node1_current_a"):
        _csv(result)
