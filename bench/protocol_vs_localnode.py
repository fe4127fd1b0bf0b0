"""The same python canopen master against our EposDrive and against canopen's LocalNode slaves, in one process.

Two workloads, written once (``configure``, ``sdo_transfers``, ``sync_cycles``) and run against both:

1. expedited SDO transfers: alternately an upload of 0x1018:01 (vendor ID, 4 bytes) and a download of
   0x60F6:01 (current P gain, 2 bytes) to node 1; transfers per wall second;
2. 3-node SYNC cycles: the master remaps TxPDO1 to 0x6064 + 0x606C (8 bytes, synchronous) and RxPDO1 to
   0x6040 + 0x2030 (4 bytes) with canopen's ``PdoMap.save()``, then per cycle sends the three RxPDOs and a
   SYNC and waits for the three TxPDOs; CPU time (``time.process_time``, all threads) per cycle.

Ours: three ``EposDrive`` under a ``Scheduler`` (ideal medium), the master on a ``LockstepNetwork``: no
threads; a send runs one 100 us tick, so the exchange takes four ticks of simulated time (three RxPDOs, the
SYNC). ``ours_cycle`` runs the rest of a 1 ms communication period too (ten ticks: the drives' 10 kHz current
loops, what a 1 kHz host costs the emulator); ``ours_exchange`` stops after the four ticks.

LocalNode: three ``canopen.LocalNode`` on their own ``canopen.Network``, the master on another, both on one
python-can virtual channel (notifier threads, wall clock). LocalNode has no SYNC consumer and its PDOs are not
tied to its dictionary (DESIGN 5), so the slave side has the glue a LocalNode user must write: on SYNC each
node's 0x6064 and 0x606C are read from its dictionary and sent as its TxPDO1; a received RxPDO1 is written to
0x6040 and 0x2030.

The ratios are ours / LocalNode (SDO: transfers per second; SYNC: CPU per cycle).

Run: ``.venv/bin/python bench/protocol_vs_localnode.py [--transfers 2000] [--cycles 1000] [--repeats 3]``
"""

from __future__ import annotations

import argparse
import os
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

import _common  # noqa: F401  (sets the import path)
import canopen
from _common import machine, median, result_line

from canopen_dict import eds_path
from epos import EposDrive
from hil.host.lockstep import LockstepNetwork
from hil.scheduler import Scheduler

NODES = (1, 2, 3)
PERIOD_US = 1000
WAIT_S = 2.0  # LocalNode: the longest wait for an answer before the run is declared broken


# -- the master's workload (the same code for both slaves) -----------------------------------------------------


class TxCounter:
    """Counts TxPDO receptions across threads (canopen calls map callbacks from its notifier thread)."""

    def __init__(self) -> None:
        self.count = 0
        self.cond = threading.Condition()

    def __call__(self, _map: Any) -> None:
        with self.cond:
            self.count += 1
            self.cond.notify_all()

    def wait_for(self, target: int) -> None:
        with self.cond:
            if not self.cond.wait_for(lambda: self.count >= target, WAIT_S):
                raise RuntimeError(f"only {self.count} of {target} TxPDOs arrived")


def configure(nodes: list[canopen.RemoteNode], counter: TxCounter) -> None:
    """Remap TxPDO1 (8 bytes) and RxPDO1 (4 bytes) over SDO, synchronous, and start the nodes."""
    for node in nodes:
        node.nmt.state = "PRE-OPERATIONAL"
        node.tpdo.read()
        node.rpdo.read()
        tx, rx = node.tpdo[1], node.rpdo[1]
        tx.clear()
        tx.add_variable(0x6064)
        tx.add_variable(0x606C)
        tx.trans_type = 1
        tx.enabled = True
        rx.clear()
        rx.add_variable(0x6040)
        rx.add_variable(0x2030)
        rx.trans_type = 1
        rx.enabled = True
        node.tpdo.save()
        node.rpdo.save()
        tx.add_callback(counter)
        node.nmt.state = "OPERATIONAL"


def sdo_transfers(node: canopen.RemoteNode, count: int) -> None:
    """``count`` expedited transfers: uploads of 0x1018:01 and downloads of 0x60F6:01, alternately."""
    vendor = node.sdo[0x1018][1]
    gain = node.sdo[0x60F6][1]
    for k in range(count // 2):
        vendor.raw  # noqa: B018  (an upload)
        gain.raw = 600 + (k & 63)


def sync_cycles(network: canopen.Network, nodes: list[canopen.RemoteNode], counter: TxCounter, cycles: int, after: Callable[[], None]) -> None:
    """``cycles`` SYNC cycles: three RxPDOs, SYNC, wait for the three TxPDOs, then ``after()``."""
    for k in range(cycles):
        for node in nodes:
            rx = node.rpdo[1]
            rx[0x6040].raw = 0x0006
            rx[0x2030].raw = k & 0x3FF
            rx.transmit()
        target = counter.count + len(nodes)
        network.sync.transmit()
        counter.wait_for(target)
        after()


# -- ours ----------------------------------------------------------------------------------------------------


def ours(transfers: int, cycles: int, *, full_period: bool) -> tuple[float, float]:
    """(SDO transfers per wall second, CPU seconds per SYNC cycle) against three EposDrive in lockstep."""
    scheduler = Scheduler([EposDrive(n) for n in NODES])
    network = LockstepNetwork(scheduler)
    network.run_for(100)  # boot-up
    nodes = [network.add_node(canopen.RemoteNode(n, eds_path())) for n in NODES]
    counter = TxCounter()
    configure(nodes, counter)
    start = time.perf_counter()
    sdo_transfers(nodes[0], transfers)
    sdo_rate = transfers / (time.perf_counter() - start)
    grid = [network.now_us]

    def rest_of_period() -> None:
        grid[0] += PERIOD_US
        if full_period:
            network.run_until(grid[0])

    cpu = time.process_time()
    sync_cycles(network, nodes, counter, cycles, rest_of_period)
    cpu_per_cycle = (time.process_time() - cpu) / cycles
    network.disconnect()
    return sdo_rate, cpu_per_cycle


# -- LocalNode ------------------------------------------------------------------------------------------------


class LocalSyncGlue:
    """The SYNC consumer and PDO-to-dictionary link that LocalNode lacks (what its user must write)."""

    def __init__(self, network: canopen.Network, slaves: list[canopen.LocalNode]) -> None:
        self.network = network
        self.slaves = slaves
        network.subscribe(0x080, self.on_sync)
        for slave in slaves:
            network.subscribe(0x200 + slave.id, self._rpdo_handler(slave))

    def on_sync(self, _can_id: int, _data: bytearray, _timestamp: float) -> None:
        for slave in self.slaves:
            position = slave.sdo[0x6064].raw
            velocity = slave.sdo[0x606C].raw
            self.network.send_message(0x180 + slave.id, struct.pack("<ii", position, velocity))

    @staticmethod
    def _rpdo_handler(slave: canopen.LocalNode) -> Callable[[int, bytearray, float], None]:
        def on_rpdo(_can_id: int, data: bytearray, _timestamp: float) -> None:
            controlword, current = struct.unpack("<Hh", bytes(data[:4]))
            slave.sdo[0x6040].raw = controlword
            slave.sdo[0x2030].raw = current

        return on_rpdo


def local(transfers: int, cycles: int, run: int) -> tuple[float, float]:
    """(SDO transfers per wall second, CPU seconds per SYNC cycle) against three canopen LocalNode slaves."""
    channel = f"epos-hil-bench-{os.getpid()}-{run}"
    slave_net = canopen.Network()
    slave_net.connect(interface="virtual", channel=channel, ignore_config=True, receive_own_messages=False)
    master = canopen.Network()
    master.connect(interface="virtual", channel=channel, ignore_config=True, receive_own_messages=False)
    try:
        slaves = [slave_net.add_node(canopen.LocalNode(n, eds_path())) for n in NODES]
        LocalSyncGlue(slave_net, slaves)
        nodes = [master.add_node(canopen.RemoteNode(n, eds_path())) for n in NODES]
        counter = TxCounter()
        configure(nodes, counter)
        start = time.perf_counter()
        sdo_transfers(nodes[0], transfers)
        sdo_rate = transfers / (time.perf_counter() - start)
        cpu = time.process_time()
        sync_cycles(master, nodes, counter, cycles, lambda: None)
        cpu_per_cycle = (time.process_time() - cpu) / cycles
    finally:
        master.disconnect()
        slave_net.disconnect()
    return sdo_rate, cpu_per_cycle


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--transfers", type=int, default=2000, help="SDO transfers per run (default 2000)")
    parser.add_argument("--cycles", type=int, default=1000, help="SYNC cycles per run (default 1000)")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each, the median is quoted (default 3)")
    args = parser.parse_args()
    if args.transfers < 2 or args.cycles < 1 or args.repeats < 1:
        parser.error("--transfers must be at least 2, --cycles and --repeats at least 1")
    print(f"python canopen master vs 3 EposDrive (lockstep) and vs 3 LocalNode (virtual bus); {machine()}")
    runs: dict[str, list[tuple[float, float]]] = {"ours_cycle": [], "ours_exchange": [], "local": []}
    for r in range(args.repeats):
        runs["ours_cycle"].append(ours(args.transfers, args.cycles, full_period=True))
        runs["ours_exchange"].append(ours(args.transfers, args.cycles, full_period=False))
        runs["local"].append(local(args.transfers, args.cycles, r))
        for name, values in runs.items():
            sdo, cpu = values[-1]
            print(f"  run {r + 1} {name:13s} SDO {sdo:8.0f} transfers/s   SYNC cycle {cpu * 1e6:8.1f} us CPU")
    sdo = {name: median([v[0] for v in values]) for name, values in runs.items()}
    cpu = {name: median([v[1] for v in values]) for name, values in runs.items()}
    print(result_line(
        "protocol_vs_localnode",
        ours_sdo_per_s=sdo["ours_cycle"],
        local_sdo_per_s=sdo["local"],
        sdo_ratio=sdo["ours_cycle"] / sdo["local"],
        ours_cycle_cpu_us=cpu["ours_cycle"] * 1e6,
        ours_exchange_cpu_us=cpu["ours_exchange"] * 1e6,
        local_cycle_cpu_us=cpu["local"] * 1e6,
        cycle_cpu_ratio=cpu["ours_cycle"] / cpu["local"],
        exchange_cpu_ratio=cpu["ours_exchange"] / cpu["local"],
    ))


if __name__ == "__main__":
    main()
