"""Lockstep real-time factor of the shipped scenarios as ``epos-hil demo`` runs them (the simulated CAN bus).

``bench/lockstep_cosim.py`` measures the co-simulation under a host on the ideal medium (a frame reaches the
others at the next tick). The scenarios put a simulated 1 Mbit/s bus between them instead
(``hil.bus.simbus.SimBus``: bit times, arbitration), with the host's layout and law of the scenario file and a
CAN trace recorded: this is what a user of ``epos-hil demo`` waits for. Each scenario is run with
``hil.scenario.run.run_lockstep`` for ``--seconds`` of simulated time; the figure is the time between the end of
the first cycle and the end of the last (the ``progress`` callback's), so that building the machine, the
configuration over SDO and the report are not in it. At the end of the first cycle, before the clock starts, the
garbage collector runs a full collection (``gc.collect()``): one that walks every object the imports and the build
made takes tens of milliseconds, and would land in some repeats and not in others (a one-off for a run, not a cost
per cycle).

- ``rehab3``: seed 003's platform, computed torque with the integral term (the main job);
- ``delta``: seed 000's Delta, computed torque on eq. 74's path;
- ``rrr``: seed 002's arm, left inverse with VS-MRAC.

Each runs ``--repeats`` times and the median is quoted; two runs must give the same frames bit for bit
(``deterministic=1``).

Run: ``.venv/bin/python bench/scenario_lockstep.py [--seconds 2.0] [--repeats 3] [--scenarios rehab3,delta,rrr]``
"""

from __future__ import annotations

import argparse
import gc
import hashlib
import time

import _common  # noqa: F401  (sets the import path)
from _common import machine, median, result_line

from hil.scenario import load_scenario
from hil.scenario.run import run_lockstep

SCENARIOS = ("rehab3", "delta", "rrr")


def run_once(name: str, seconds: float) -> tuple[float, float, str]:
    """Real-time factor and wall us per cycle of one run (first cycle's end to the last's), and its frames' digest."""
    marks: list[float] = []

    def progress(done: int, of: int) -> None:
        if done == 1:
            gc.collect()  # the build's garbage and long-lived objects, before the clock starts (module docstring)
        if done == 1 or done == of:
            marks.append(time.perf_counter())

    scenario = load_scenario(name)
    result = run_lockstep(scenario, duration_s=seconds, progress=progress)
    if result.error is not None:
        raise SystemExit(f"{name}: the run failed: {result.error}")
    if len(marks) != 2:
        raise SystemExit(f"{name}: too short a run to time ({len(marks)} marks); give more --seconds")
    cycles = round(seconds * 1e6 / scenario.host.period_us) - 1
    wall = marks[1] - marks[0]
    digest = hashlib.sha256()
    for frame in result.frames:
        digest.update(f"{frame.timestamp_us} {frame.can_id} {frame.rtr} {frame.error} ".encode() + bytes(frame.data))
    return cycles * scenario.host.period_us * 1e-6 / wall, wall / cycles * 1e6, digest.hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per run (default 2.0)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per scenario, the median is quoted (default 3)")
    parser.add_argument("--scenarios", default=",".join(SCENARIOS), help="comma-separated shipped scenarios")
    args = parser.parse_args()
    if args.seconds <= 0 or args.repeats < 1:
        parser.error("--seconds must be positive and --repeats at least 1")
    names = [name.strip() for name in args.scenarios.split(",") if name.strip()]
    print(machine())
    figures: dict[str, object] = {"seconds": args.seconds, "repeats": args.repeats}
    deterministic = True
    for name in names:
        runs = [run_once(name, args.seconds) for _ in range(args.repeats)]
        for rtf, us, digest in runs:
            print(f"  {name}: real-time factor {rtf:.3f} ({us:.0f} us of wall time per cycle), frames {digest}")
        deterministic &= len({digest for *_, digest in runs}) == 1
        rtf = median([r[0] for r in runs])
        us = median([r[1] for r in runs])
        print(f"  {name}  median real-time factor {rtf:.3f} ({us:.0f} us per cycle)")
        figures[f"{name}_rtf"] = rtf
        figures[f"{name}_us_per_cycle"] = us
        figures[f"{name}_digest"] = runs[0][2]
    figures["deterministic"] = int(deterministic)
    print(result_line("scenario_lockstep", **figures))


if __name__ == "__main__":
    main()
