"""Lockstep rig of the fault matrix (tests/robustness/test_fault_matrix.py): free-shaft EPOS2s on a seeded
SimBus, a python canopen host on a LockstepNetwork, and a cyclic current-mode host with a heartbeat.

The host is what a real one would be: it configures each drive over SDO, tells it to watch the host's
heartbeat (0x1016:01 = master node << 16 | consumer time), produces that heartbeat itself (node 100, COB-ID
0x764, every ``HEARTBEAT_PERIOD_MS``) and runs :class:`hil.host.controller.CyclicController` (SYNC,
TxPDO actual values, a speed-holding law, RxPDO current set values). Where the bus loses frames, every SDO
step is retried (:func:`retry`) and NMT Operational is confirmed from statusword bit 9, because an NMT
command has no answer.

Simulated time only; the one wall-clock quantity is canopen's SDO response time-out, which in lockstep only
decides how long a lost answer is waited for (an answer that comes is always queued before canopen starts
waiting: ``LockstepNetwork.send_message`` runs the bus until it has settled).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
from canopen.profiles.p402 import BaseNode402
from canopen.sdo import SdoAbortedError, SdoCommunicationError, SdoVariable

from epos import EposDrive
from epos.drive import DriveConfig
from epos.frames import CanFrame
from epos.motor.dc_motor import MotorParameters
from hil.bus.simbus import FaultConfig, SimBus
from hil.host.controller import CycleSample, CyclicController
from hil.host.epos2 import (
    CURRENT_MODE_COMPACT,
    Epos2Error,
    MaxonMode,
    PdoLayout,
    apply_pdo_layout,
    enable,
    fault_reset,
    read_statusword,
    set_operation_mode,
)
from hil.host.lockstep import LockstepNetwork
from hil.host.session import add_epos2_nodes
from hil.host.trajectories import Reference
from hil.scheduler import Scheduler
from plant.transmission import Coupling, GearTransmission

T = TypeVar("T")

MASTER_NODE = 100
HEARTBEAT_ID = 0x700 + MASTER_NODE
HEARTBEAT_PERIOD_MS = 20
PERIOD_US = 1000  # SYNC period of the cyclic host
BITRATE = 1_000_000
EMCY_BASE = 0x80
SYNC_ID = 0x080
#: canopen's wait for an SDO answer. In lockstep an answer that comes is queued before canopen waits, so
#: this only bounds the wait for a lost one (canopen's 0.3 s default would make each lost frame cost that).
SDO_TIMEOUT_S = 0.005
SW_REMOTE = 0x0200  # statusword bit 9: NMT Operational
CONTROLLER_ERRORS = (Epos2Error, SdoCommunicationError, SdoAbortedError)


class SpeedHold:
    """A proportional speed law on free shafts: ``tau = gain (omega_ref - omega)`` per joint (N m).

    With the RE 40's rotor (15.7 g cm^2 with the gear's share) and ``gain`` = 1 mN m s/rad the closed loop's
    time constant is J / gain = 16 ms; ``gain T / J`` = 0.06 per 1 ms sample keeps it far from instability.
    """

    space = "joint"
    output = "torque"

    def __init__(self, n_joints: int, gain_nm_s_rad: float = 1e-3, period_s: float = PERIOD_US * 1e-6) -> None:
        self.n_joints = n_joints
        self.gain = gain_nm_s_rad
        self.period_s = period_s

    def reset(self) -> None:
        """Stateless."""

    def update(self, t_s: float, q: np.ndarray, qd: np.ndarray, reference: Reference) -> np.ndarray:
        return self.gain * (np.asarray(reference.velocity, dtype=float) - qd)


@dataclass
class ConstantSpeed:
    """Joint-space reference: every joint at ``omega_rad_s``."""

    n_joints: int
    omega_rad_s: float
    space: str = "joint"

    def __call__(self, t_s: float) -> Reference:
        zeros = np.zeros(self.n_joints)
        return Reference(zeros, np.full(self.n_joints, self.omega_rad_s), zeros)


def rpm_to_rad_s(speed_rpm: float) -> float:
    return speed_rpm * 2.0 * np.pi / 60.0


def retry(action: Callable[[], T], *, attempts: int = 8, failures: list[Exception] | None = None) -> T:
    """Run ``action`` until it does not raise a communication error (at most ``attempts`` times).

    Each failure (an SDO answer lost: canopen's time-out, or a helper's :class:`Epos2Error` wrapping it) is
    appended to ``failures``; the last one propagates if every attempt fails.
    """
    for attempt in range(attempts):
        try:
            return action()
        except CONTROLLER_ERRORS as exc:
            if failures is not None:
                failures.append(exc)
            if attempt == attempts - 1:
                raise
    raise AssertionError("unreachable")


@dataclass
class Rig:
    """Drives, medium, scheduler, the canopen host and the frames seen on the bus."""

    drives: dict[int, EposDrive]
    bus: SimBus
    network: LockstepNetwork
    nodes: dict[int, BaseNode402]
    trace: list[CanFrame] = field(default_factory=list)
    heartbeats_sent_us: list[int] = field(default_factory=list)
    sdo_failures: list[Exception] = field(default_factory=list)
    controller: CyclicController | None = None
    _cycle_start_us: int = 0  # simulated time of the cyclic loop's cycle 0 (start)

    @property
    def now_us(self) -> int:
        return self.network.now_us

    def close(self) -> None:
        self.network.disconnect()

    # -- what the bus carried ------------------------------------------------------------------------------

    def frames(self, can_id: int, since_us: int = 0) -> list[CanFrame]:
        """Frames with this identifier that went over the bus (any sender), end-of-frame stamped."""
        return [f for f in self.trace if f.can_id == can_id and not f.error and f.timestamp_us >= since_us]

    def emcy(self, node_id: int, since_us: int = 0) -> list[tuple[int, int, int]]:
        """(error code, error register, end-of-frame time) of each EMCY the drive put on the bus."""
        return [
            (int.from_bytes(f.data[:2], "little"), f.data[2], f.timestamp_us)
            for f in self.frames(EMCY_BASE + node_id, since_us)
        ]

    def emcy_received(self, node_id: int) -> list[int]:
        """Error codes of the EMCYs that reached the host (canopen's side of the bus)."""
        return [int.from_bytes(f.data[:2], "little") for f in self.network.received if f.can_id == EMCY_BASE + node_id]

    def transmission_start_us(self, frame: CanFrame) -> float:
        """When the delivered ``frame`` (from :attr:`trace`) started on the wire (SimBus log), us."""
        for item in reversed(self.bus.log):
            if item.outcome == "delivered" and item.frame.can_id == frame.can_id and item.frame.data == frame.data:
                end_us = -(-(item.end_ns - 3 * self.bus.bit_time_ns) // 1000)  # EOF end, before the intermission
                if end_us == frame.timestamp_us:
                    return item.start_ns / 1000
        raise AssertionError(f"frame {frame} not in the bus log")

    # -- host services -------------------------------------------------------------------------------------

    def heartbeat(self) -> None:
        """The host's heartbeat (state Operational), as its producer would send it."""
        self.heartbeats_sent_us.append(self.now_us)
        self.network.send_message(HEARTBEAT_ID, b"\x05")

    def last_heartbeat_received_us(self, node_id: int) -> int:
        """The tick at which the drive took in the host's last heartbeat that reached the bus.

        A drive processes a frame at the first 100 us tick at or after its end of frame; a bus-off drive
        hears nothing.
        """
        frames = self.frames(HEARTBEAT_ID)
        assert frames, "no host heartbeat reached the bus"
        return -(-frames[-1].timestamp_us // 100) * 100

    def watch_master(self, consumer_ms: int) -> None:
        """0x1016:01 on every drive: watch node 100's heartbeat with ``consumer_ms``."""
        for node in self.nodes.values():
            retry(lambda node=node: sdo_write(node, 0x1016, 1, (MASTER_NODE << 16) | consumer_ms), failures=self.sdo_failures)

    def controller_for(self, speed_rpm: float, layout: PdoLayout = CURRENT_MODE_COMPACT) -> CyclicController:
        n = len(self.nodes)
        coupling = Coupling([GearTransmission(1.0, name=f"motor{node_id}") for node_id in self.nodes])
        controller = CyclicController(
            self.network,
            list(self.nodes.values()),
            SpeedHold(n),
            ConstantSpeed(n, rpm_to_rad_s(speed_rpm)),
            coupling,
            period_us=PERIOD_US,
            motors=MotorParameters.maxon_148867(),
            layout=layout,
            # The cases watch the drives' own reactions while the host goes on through a loss (a bus-off of
            # 300 cycles, say): the host's missing-cycles stop would end them first. It has its own test
            # (tests/integration/test_failures_reported.py).
            max_missing_cycles=None,
        )
        self.controller = controller
        return controller

    def configure(self, controller: CyclicController, nodes: Sequence[BaseNode402] | None = None) -> None:
        """:meth:`CyclicController.configure`, step by step with retries (a lossy bus), NMT start confirmed.

        ``nodes``: only these drives (one that was reset, say); the others are left running.
        """
        failures = self.sdo_failures
        chosen = list(controller.nodes if nodes is None else nodes)
        for node in chosen:
            retry(lambda node=node: fault_reset(node), failures=failures)
            retry(lambda node=node: set_operation_mode(node, MaxonMode.CURRENT), failures=failures)
            retry(lambda node=node: apply_pdo_layout(node, controller.layout), failures=failures)
        controller.counts_per_turn = np.array(
            [4 * retry(lambda node=node: sdo_read(node, 0x2210, 1), failures=failures) for node in controller.nodes]
        )
        controller.current_limits_ma = np.array(
            [retry(lambda node=node: sdo_read(node, 0x6410, 2), failures=failures) for node in controller.nodes]
        )
        for node in chosen:
            retry(lambda node=node: sdo_write(node, 0x2030, 0, 0), failures=failures)
            start_operational(node, failures)
            controller._preload(node, 0)  # the RxPDO buffers: controlword 0x000F, 0 mA
            retry(lambda node=node: enable(node, halt=False), failures=failures)

    def cycle(self, controller: CyclicController, *, heartbeat: bool = True, sync: bool = True) -> CycleSample | None:
        """One host cycle: SYNC, actual values, law, set values (``sync`` False: the host skips it all),
        and every ``HEARTBEAT_PERIOD_MS`` cycles the heartbeat."""
        k = controller.cycle
        sample = None
        if sync:
            sample = controller.step()
        else:
            controller.cycle = k + 1
            self.network.run_until(max(self.now_us, self._cycle_start_us + (k + 1) * PERIOD_US))
        if heartbeat and k % HEARTBEAT_PERIOD_MS == 0:
            self.heartbeat()
        return sample

    def start(self, controller: CyclicController, *, prime_limit: int = 20) -> None:
        """:meth:`CyclicController.start`, after SYNCs until every drive's TxPDOs have come once.

        The loop judges each drive's state from canopen's PDO cache; before a drive's first statusword
        TxPDO has arrived that cache reads 0 (Not Ready to Switch On), so a host on a lossy bus waits for
        the first PDOs before it starts (at most ``prime_limit`` SYNCs).
        """
        numbers = [pdo.number for pdo in controller.layout.tx]
        for _ in range(prime_limit):
            if all(node.tpdo[n].timestamp is not None for node in controller.nodes for n in numbers):
                break
            self.network.sync.transmit()
            self.network.run_for(PERIOD_US - 100)
        else:
            raise AssertionError(f"TxPDOs still missing after {prime_limit} SYNCs")
        controller.start()
        self._cycle_start_us = self.now_us

    def run_cycles(self, controller: CyclicController, cycles: int, **kwargs: bool) -> list[CycleSample]:
        samples = []
        for _ in range(cycles):
            sample = self.cycle(controller, **kwargs)
            if sample is not None:
                samples.append(sample)
        return samples

    def idle(self, duration_us: int) -> None:
        """Let simulated time pass with the host silent (no SYNC, no heartbeat, nothing)."""
        self.network.run_for(duration_us)

    def speeds_rpm(self) -> list[float]:
        return [d.motor.omega_rad_s * 60.0 / (2.0 * np.pi) for d in self.drives.values()]


def sdo_variable(node: BaseNode402, index: int, sub: int) -> SdoVariable:
    obj = node.sdo[index]
    return obj if isinstance(obj, SdoVariable) else obj[sub]


def sdo_read(node: BaseNode402, index: int, sub: int = 0) -> int:
    return int(sdo_variable(node, index, sub).raw)


def sdo_write(node: BaseNode402, index: int, sub: int, value: int) -> None:
    sdo_variable(node, index, sub).raw = value


def start_operational(node: BaseNode402, failures: list[Exception], attempts: int = 8) -> None:
    """NMT Start, repeated until statusword bit 9 (NMT Operational) confirms it: NMT is unconfirmed."""
    for _ in range(attempts):
        node.nmt.state = "OPERATIONAL"
        if retry(lambda: read_statusword(node), failures=failures) & SW_REMOTE:
            return
    raise AssertionError(f"node {node.id}: not Operational after {attempts} NMT start commands")


def make_rig(
    node_ids: Sequence[int] = (1, 2),
    *,
    faults: FaultConfig | None = None,
    seed: int = 0,
    config: DriveConfig | None = None,
    sdo_attempts: int = 1,
) -> Rig:
    """Free-shaft drives on a SimBus (seeded when faults are given), the host, one tick run (boot-up).

    ``sdo_attempts``: canopen's ``SdoClient.MAX_RETRIES``, how often one SDO request is sent before canopen
    gives up (its default 1: a lost request or answer is an error at once; a host on a lossy bus raises it).
    """
    drives = {n: EposDrive(n, config) for n in node_ids}
    rng = np.random.default_rng(seed) if faults is not None else None
    bus = SimBus(BITRATE, faults=faults, rng=rng) if faults is not None else SimBus(BITRATE)
    scheduler = Scheduler(list(drives.values()), medium=bus)
    network = LockstepNetwork(scheduler)
    rig = Rig(drives, bus, network, {})
    network.taps.append(rig.trace.append)
    for node in add_epos2_nodes(network, node_ids, sdo_timeout_s=SDO_TIMEOUT_S):
        node.sdo.MAX_RETRIES = sdo_attempts
        rig.nodes[node.id] = node
    network.run_for(100)
    return rig
