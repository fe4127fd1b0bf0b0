"""The ideal medium's tables taken once: who receives a frame, and frames a quiet stretch ends with, in order.

``Scheduler`` keeps, per sender, the receivers a frame goes to (every drive but the sender: by its index for the
drives' own frames, by its node ID for a frame injected in a drive's name, all of them for a frame from outside),
and skips sorting a quiet stretch's last frames when its group says they come in node-ID order
(``frames_in_node_order``). Checked against what the step order says, and a co-simulation whose joint order is not
the node-ID order (its frames sorted) against the same run ticked one by one.
"""

from __future__ import annotations

import pytest
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from epos import EposDrive
from epos.frames import CanFrame
from hil.cosim import CoSimulation, seed003_coupling
from hil.host.lockstep import LockstepNetwork
from hil.scheduler import HOST, Scheduler
from plant._jit import JIT_ENABLED
from plant.rehab_platform import make_plant

from .cosim_doubles import count_quiet_ticks
from .fakes import EchoDrive


@pytest.mark.parametrize(
    ("sender", "deaf"), [(HOST, None), (2, 2), (1, 1), (9, None), ("bus", None)], ids=str
)
def test_an_injected_frame_reaches_every_drive_but_the_one_it_is_sent_as(sender: object, deaf: int | None) -> None:
    drives = [EchoDrive(n) for n in (3, 1, 2)]
    scheduler = Scheduler(drives)
    scheduler.run_until(200)  # the boot-ups, heard at tick 100
    frame = CanFrame(0x123, b"\x01", timestamp_us=7)
    scheduler.inject(frame, sender=sender)  # type: ignore[arg-type]
    scheduler.run_until(300)
    for drive in drives:
        heard = [f for f in drive.received if f.can_id == 0x123]
        assert heard == ([] if drive.node_id == deaf else [CanFrame(0x123, b"\x01", timestamp_us=200)])
        boot_ups = sorted(f.can_id for f in drive.received if f.can_id >= 0x700)
        assert boot_ups == [0x700 + n for n in (1, 2, 3) if n != drive.node_id]  # never its own


def test_a_group_in_node_order_says_so() -> None:
    in_order = CoSimulation([EposDrive(n) for n in (1, 2, 3)], seed003_coupling(), make_plant(), clamped=True)
    shuffled = CoSimulation([EposDrive(n) for n in (3, 1, 2)], seed003_coupling(), make_plant(), clamped=True)
    assert in_order.frames_in_node_order and not shuffled.frames_in_node_order
    assert in_order.make_scheduler()._made_in_order and not shuffled.make_scheduler()._made_in_order


def _txpdos_after_syncs(nodes: tuple[int, ...], quiet: bool) -> tuple[list[CanFrame], int]:
    """Seed 003's platform held, its drives in joint order ``nodes`` with TxPDO 1 synchronous, three SYNCs: what the
    host received, and the ticks run in quiet stretches."""
    cosim = CoSimulation([EposDrive(n) for n in nodes], seed003_coupling(), make_plant(), clamped=True)
    cosim.quiet_ticks = quiet
    network = LockstepNetwork(cosim.make_scheduler())
    network.run_for(100)
    for n in nodes:
        node = BaseNode402(n, eds_path())
        network.add_node(node)
        node.sdo[0x1800][2].raw = 1  # TxPDO 1 on every SYNC
    network.nmt.state = "OPERATIONAL"
    network.run_until(network.now_us - network.now_us % 1000 + 1200)
    counted = count_quiet_ticks(cosim)
    start = len(network.received)
    for _ in range(3):
        network.sync.transmit()  # the TxPDOs are made in a stretch of one tick (quiet) or by the ordinary tick
        network.run_until(network.now_us + 900)
    return network.received[start:], counted[0]


@pytest.mark.parametrize("nodes", [(1, 2, 3), (3, 1, 2)], ids=["in-order", "shuffled"])
def test_the_frames_a_stretch_ends_with_go_out_in_node_id_order(nodes: tuple[int, ...]) -> None:
    plain, none = _txpdos_after_syncs(nodes, False)
    quiet, ran = _txpdos_after_syncs(nodes, True)
    assert none == 0
    if JIT_ENABLED:
        assert ran > 0
    assert [f.can_id for f in plain] == [0x181, 0x182, 0x183] * 3
    assert quiet == plain
