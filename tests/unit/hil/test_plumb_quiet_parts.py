"""The parts of a quiet stretch through a timed medium: each runs up to the next tick that delivers anything.

``Scheduler.run_quiet(through_deliveries=True)`` hands ``CoSimulation.run_quiet_ticks`` a ``segment`` callback
that says how many ticks the next part may run: up to the tick that hands out the next delivery
(``SimBus.idle_until_us``). Checked here on an idle bus with error events far apart: the parts are that long (not
one tick each), and the run gives the same bits as stepping one tick at a time.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from epos import EposDrive
from hil.bus.simbus import FaultConfig, SimBus
from hil.cosim import CoSimulation, seed003_coupling
from plant.rehab_platform import make_plant

_ERRORS_AT_US = (1550, 2730, 2760)


def _run(quiet: bool) -> tuple[CoSimulation, list[int], list[tuple[int, bool]]]:
    """Seed 003's platform held by three booted drives on a SimBus whose only traffic after the boot-ups is error
    frames at ``_ERRORS_AT_US``, run to 4 ms; the parts' lengths that ``segment`` gave, and the bus as monitored."""
    drives = [EposDrive(n) for n in (1, 2, 3)]
    cosim = CoSimulation(drives, seed003_coupling(), make_plant(), clamped=True)
    cosim.quiet_ticks = quiet
    scheduler = cosim.make_scheduler(medium=SimBus(faults=FaultConfig(error_frames_at_us=_ERRORS_AT_US)))
    seen: list[tuple[int, bool]] = []
    scheduler.monitor = lambda frame: seen.append((scheduler.now_us, frame.error))
    scheduler.run_until(1000)  # the boot-ups
    parts: list[int] = []
    inner = cosim.run_quiet_ticks

    def recording(now_us: int, max_ticks: int, segment: Any = None) -> int:
        def part(start_us: int, ticks_left: int) -> int:
            ticks = int(segment(start_us, ticks_left))
            parts.append(ticks)
            return ticks

        return inner(now_us, max_ticks, None if segment is None else part)

    cosim.run_quiet_ticks = recording  # type: ignore[method-assign]
    scheduler.run_until(4000)
    return cosim, parts, seen


def test_a_part_runs_up_to_the_tick_of_the_next_delivery_with_the_same_bits() -> None:
    plain, none, plain_seen = _run(False)
    quiet, parts, seen = _run(True)
    assert not none
    # A stretch runs past one whole millisecond (its 1 kHz tasks between two parts of the loop) up to the next one,
    # and ends at 4000 us (run_until's target); an error frame is handed out at the first tick after its flag
    # (1550 us: at 1600; 2730 and 2760: the second waits for the bus, both at 2800), and a part starts at that
    # tick. Stretch [1000, 2000]: the segment gives 6 ticks from 1000 (to 1500), of which the part runs the whole
    # millisecond's tick only, then 5 from 1100 and 5 from 1600; stretch [2100, 3900]: 7 from 2100, 12 from 2800
    # (the part runs to 3000), 9 from 3100.
    assert parts == [6, 5, 5, 7, 12, 9]
    assert seen == plain_seen and [t for t, error in seen if error] == [1600, 2800, 2800]
    for name in ("t_us", "q", "qd", "motor_torque_nm", "joint_torque"):
        np.testing.assert_array_equal(getattr(quiet.history(), name), getattr(plain.history(), name), err_msg=name)
    assert [d.frames_ignored for d in quiet.drives] == [d.frames_ignored for d in plain.drives]
    assert quiet.now_us == plain.now_us == 4000
