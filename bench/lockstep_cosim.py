"""Lockstep real-time factor of three co-simulated EPOS2s under a python canopen host at 1 kHz.

Each system is built as docs/control-laws.md builds the rehabilitation platform: three ``EposDrive`` (10 kHz
current loops) coupled to the plant (``hil.cosim.CoSimulation``, default plant step and scheme), a
``LockstepNetwork`` host in the same process running a ``CyclicController`` (SYNC, TxPDOs, the law, RxPDO
current set-points every 1 ms). Configuration (SDO, NMT, enable) is not timed; ``controller.run(seconds)`` is.

- ``rehab``: seed 003's platform, ``ComputedTorqueIntegral`` with eq. 98's gains towards (0.1, 0.1, 0.552) m,
  exactly the docs example;
- ``delta``: seed 000's Delta (Table IV, RE 40 on 230:1 at 0.68), ``PdComputedTorque`` holding a joint set-point;
- ``rrr``: seed 002's arm (Table 3, its 96:1 motors with the plausible 0.04 mH winding), ``PdComputedTorque``
  holding a joint set-point.

The real-time factor is simulated seconds per wall second (above 1: faster than real time). The garbage collector
runs a full collection (``gc.collect()``) after the build, before the clock starts: a collection that walks every
object the imports and the build made takes tens of milliseconds, and would land in some one-second repeats and not
in others (a full collection of those objects is a one-off for a run, not a cost per cycle). Each system runs
``--repeats`` times; the median is quoted. Two runs of one system must give the same records bit for bit
(``deterministic=1``).

``--breakdown`` adds one run per system with its parts timed (plant step, drives, the rest of the coupled tick,
the scheduler, the quiet stretches run at once by ``CoSimulation.run_quiet_ticks``, the host), in microseconds of
wall time per 100 us tick (averaged over all ticks, quiet or not), and the bound the host's share alone puts on
the real-time factor (``<system>_host_bound_rtf``: 100 us / host us per tick, the factor with drives and plant
that cost nothing).

Run: ``.venv/bin/python bench/lockstep_cosim.py [--seconds 1.0] [--repeats 3] [--systems rehab,delta,rrr] [--breakdown]``
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import hashlib
import time
from collections.abc import Callable
from typing import Any

import _common  # noqa: F401  (sets the import path)
import numpy as np
from _common import machine, median, result_line
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from epos import EposDrive, MotorParameters
from epos.drive import DriveConfig
from hil.cosim import CoSimulation, CoupledPlant, seed003_coupling
from hil.host.control_laws import SEED003_EQ98, ComputedTorqueIntegral, PdComputedTorque
from hil.host.controller import CyclicController
from hil.host.lockstep import LockstepNetwork
from hil.host.trajectories import SetPoint
from plant.transmission import Coupling, GearTransmission

NODES = (1, 2, 3)
PERIOD_US = 1000
# The Delta's drive train of docs/plant-delta.md: RE 40 on a GP 52 C 230:1 (four stages, 68 %).
DELTA_RATIO, DELTA_EFFICIENCY = 230.0, 0.68
DELTA_Q0_POINT_M = (0.0, 0.0, -1.65)  # the centre of seed 000's eq. 74 path
RRR_Q0_RAD = (0.0, 0.6, -0.9)
RRR_ROTOR_INERTIA_KG_M2 = 1e-9  # the seed gives none; a 6-8 mm coreless rotor's order of magnitude


@dataclasses.dataclass
class Bench:
    controller: CyclicController
    cosim: CoSimulation
    network: LockstepNetwork


def _host(plant: Any, coupling: Coupling, motor: MotorParameters, law_for: Callable[[Any], Any], trajectory: Any, q0: Any, config: DriveConfig | None) -> Bench:
    drives = [EposDrive(n, config) if config is not None else EposDrive(n) for n in NODES]
    cosim = CoSimulation(drives, coupling, plant, q0=q0, clamped=True, record=True)
    network = LockstepNetwork(cosim.make_scheduler())
    network.run_for(100)  # power-on: the boot-up frames
    nodes = []
    for n in NODES:
        node = BaseNode402(n, eds_path())
        network.add_node(node)
        node.sdo[0x60F6][1].raw = 644  # seed 003's current loop (sec. 3.1.2.2)
        node.sdo[0x60F6][2].raw = 2236
        nodes.append(node)
    host_model = CoupledPlant(type(plant)(plant.params), coupling, motor.rotor_inertia_kg_m2)
    law = law_for(host_model)
    controller = CyclicController(network, nodes, law, trajectory, coupling, period_us=PERIOD_US, motors=motor)
    controller.configure(home_q=np.asarray(q0, dtype=float))
    cosim.release()
    return Bench(controller, cosim, network)


def build_rehab() -> Bench:
    """docs/control-laws.md's example."""
    from plant.rehab_platform import RehabPlatform

    plant = RehabPlatform()
    motor = MotorParameters.maxon_148867()
    law = lambda model: ComputedTorqueIntegral(model, SEED003_EQ98, period_s=1e-3)  # noqa: E731
    return _host(plant, seed003_coupling(), motor, law, SetPoint((0.1, 0.1, 0.552)), plant.home_configuration(), None)


def build_delta() -> Bench:
    from plant.delta_robot import DeltaParameters, DeltaRobot

    # Table IV's I_m is replaced by the RE 40's rotor, reflected through the gear by the co-simulation.
    plant = DeltaRobot(dataclasses.replace(DeltaParameters.table_iv(), i_m_kg_m2=0.0))
    coupling = Coupling([GearTransmission(DELTA_RATIO, DELTA_EFFICIENCY, name=f"q{i + 1}") for i in range(3)])
    q0 = plant.inverse_kinematics(np.array(DELTA_Q0_POINT_M))
    motor = MotorParameters.maxon_148867()
    law = lambda model: PdComputedTorque(model, period_s=1e-3)  # noqa: E731
    return _host(plant, coupling, motor, law, SetPoint(tuple(q0), space="joint"), q0, None)


def build_rrr() -> Bench:
    from plant.rrr_arm import MotorParameters as RrrMotor
    from plant.rrr_arm import RrrArm, RrrParameters, VoltageMotor

    plant = RrrArm(RrrParameters.table_3())
    coupling = Coupling([VoltageMotor().transmission(name=f"q{i + 1}") for i in range(3)])
    m = RrrMotor.for_current_loop()
    motor = MotorParameters(
        resistance_ohm=m.resistance_ohm,
        inductance_h=m.inductance_h,
        torque_constant_nm_a=m.torque_constant_nm_a,
        back_emf_v_s_rad=m.back_emf_v_s_rad,
        rotor_inertia_kg_m2=RRR_ROTOR_INERTIA_KG_M2,
    )
    law = lambda model: PdComputedTorque(model, period_s=1e-3)  # noqa: E731
    return _host(plant, coupling, motor, law, SetPoint(RRR_Q0_RAD, space="joint"), np.array(RRR_Q0_RAD), DriveConfig(motor=motor))


SYSTEMS: dict[str, Callable[[], Bench]] = {"rehab": build_rehab, "delta": build_delta, "rrr": build_rrr}


def run_once(build: Callable[[], Bench], seconds: float) -> tuple[float, str]:
    """Wall time of ``seconds`` of lockstep simulation, and a digest of what it produced."""
    bench = build()
    # The build's garbage and long-lived objects are collected before the clock starts: else a full collection
    # (tens of ms, walking every object the imports and the build made) lands in some repeats and not in others.
    gc.collect()
    start = time.perf_counter()
    record = bench.controller.run(seconds)
    wall = time.perf_counter() - start
    digest = hashlib.sha256()
    for name, value in sorted(record.as_dict().items()):
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(value).tobytes())
    history = bench.cosim.history()
    digest.update(history.q.tobytes() + history.qd.tobytes() + history.motor_torque_nm.tobytes())
    bench.controller.shutdown()
    bench.network.disconnect()
    return wall, digest.hexdigest()


def breakdown(build: Callable[[], Bench], seconds: float) -> dict[str, float]:
    """Wall time per 100 us tick (us) in the plant step, the drives' two tick halves, the rest of the coupled tick,
    the quiet stretches, the rest of the scheduler's work, and the host (everything outside the scheduler, and the
    drives' frames handed to canopen inside it), from one timed run.

    ``quiet`` is the time in ``CoSimulation.run_quiet_ticks`` (the drives' hand-over with the frames they take in,
    such as the SYNC and its TxPDOs, the compiled stretch, and the 1 kHz tasks of a stretch that ends at a whole
    millisecond); ``plant``, ``drives`` and ``coupling`` are those of the ticks run one by one (none, where every
    tick is quiet). Each part is wrapped in ``time.perf_counter_ns`` (about 0.3 us per call on top), so
    the parts add up to a little more than an unwrapped run.
    """
    import hil.cosim as cosim_module
    import hil.scheduler as scheduler_module

    totals: dict[str, int] = {}
    originals = []

    def wrap(owner: Any, attribute: str, key: str) -> None:
        inner = getattr(owner, attribute)
        originals.append((owner, attribute, inner))

        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter_ns()
            try:
                return inner(*args, **kwargs)
            finally:
                totals[key] = totals.get(key, 0) + time.perf_counter_ns() - start

        setattr(owner, attribute, timed)

    bench = build()
    gc.collect()  # as in run_once
    wrap(cosim_module.CoSimulation, "_plant_step", "plant")
    wrap(cosim_module.CoSimulation, "_tick", "tick")
    wrap(cosim_module.CoSimulation, "run_quiet_ticks", "quiet")
    # The scheduler's two entry points (neither calls the other): a tick run one by one, or a stretch.
    wrap(scheduler_module.Scheduler, "step", "scheduler")
    wrap(scheduler_module.Scheduler, "run_quiet", "scheduler")
    wrap(EposDrive, "advance_to_port", "drives")
    wrap(EposDrive, "finish_tick", "drives")
    # The drives' frames handed to canopen (LockstepNetwork._deliver, the scheduler's sink: canopen's notify and the
    # TxPDO maps' callbacks), inside the scheduler's calls but the host's work.
    wrap(bench.network.scheduler, "sink", "deliveries")
    try:
        start = time.perf_counter_ns()
        bench.controller.run(seconds)
        wall = time.perf_counter_ns() - start
    finally:
        for owner, attribute, inner in reversed(originals):
            setattr(owner, attribute, inner)
        bench.controller.shutdown()
        bench.network.disconnect()
    ticks = seconds * 1e4
    per_tick = {k: v / 1e3 / ticks for k, v in totals.items()}
    get = per_tick.get
    return {
        "plant": get("plant", 0.0),
        "drives": get("drives", 0.0),
        "coupling": get("tick", 0.0) - get("plant", 0.0) - get("drives", 0.0),
        "scheduler": get("scheduler", 0.0) - get("tick", 0.0) - get("quiet", 0.0) - get("deliveries", 0.0),
        "quiet": get("quiet", 0.0),
        "host": (wall / 1e3 - totals.get("scheduler", 0) / 1e3) / ticks + get("deliveries", 0.0),
        "total": wall / 1e3 / ticks,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="simulated seconds per run (default 1.0)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per system, the median is quoted (default 3)")
    parser.add_argument("--systems", default=",".join(SYSTEMS), help="comma-separated subset of rehab,delta,rrr")
    parser.add_argument("--breakdown", action="store_true", help="one more run per system, timing its parts")
    args = parser.parse_args()
    if not args.seconds > 0 or args.repeats < 1:
        parser.error("--seconds must be positive and --repeats at least 1")
    names = [s.strip() for s in args.systems.split(",") if s.strip()]
    unknown = [s for s in names if s not in SYSTEMS]
    if unknown:
        parser.error(f"unknown systems {unknown}; known: {', '.join(SYSTEMS)}")
    print(f"lockstep co-simulation, 3 drives + plant + canopen host at 1 kHz, {args.seconds} s simulated per run; {machine()}")
    figures: dict[str, object] = {"seconds": args.seconds, "repeats": args.repeats}
    deterministic = True
    for name in names:
        walls, digests = [], set()
        for _ in range(args.repeats):
            wall, digest = run_once(SYSTEMS[name], args.seconds)
            walls.append(wall)
            digests.add(digest)
            print(f"  {name:6s} wall {wall:7.3f} s  real-time factor {args.seconds / wall:6.3f}  digest {digest[:12]}")
        deterministic &= len(digests) == 1
        rtf = args.seconds / median(walls)
        figures[f"{name}_rtf"] = rtf
        figures[f"{name}_us_per_tick"] = median(walls) / (args.seconds * 1e4) * 1e6
        print(f"  {name:6s} median real-time factor {rtf:.3f} ({figures[f'{name}_us_per_tick']:.1f} us of wall time per 100 us tick)")
        if args.breakdown:
            parts = breakdown(SYSTEMS[name], args.seconds)
            print(f"  {name:6s} us per tick: " + ", ".join(f"{k} {v:.1f}" for k, v in parts.items()))
            for k in ("plant", "drives", "quiet", "host"):
                figures[f"{name}_{k}_us"] = parts[k]
            # The host alone (canopen, the law, the cycle's own work) takes this share of each tick's wall time: with
            # drives and plant that cost nothing the real-time factor could not exceed 100 us / host_us.
            figures[f"{name}_host_bound_rtf"] = 100.0 / parts["host"]
            print(f"  {name:6s} the host alone bounds the real-time factor at {100.0 / parts['host']:.2f}")
    figures["deterministic"] = int(deterministic)
    print(result_line("lockstep_cosim", **figures))


if __name__ == "__main__":
    main()
