"""A host program for the "host process killed mid-motion" case of the fault matrix, run as a child process.

``python -m tests.robustness.fault_host_process URL --nodes 1,2 --consumer-ms 200 --heartbeat-ms 20
--speed-rpm 1000`` connects a python canopen master to the emulator's python-can-remote server at ``URL``
and does what a host of real EPOS2s does before it moves them: on each drive it sets the heartbeat
consumer 0x1016:01 to watch this host (node 100) with the given time, starts NMT Operational, selects
velocity mode (-2) with the set value 0x206B and enables the power stage; its own heartbeat (0x764, state
Operational) goes out every ``--heartbeat-ms`` from a thread of this process (not python-can's periodic
send, which python-can-remote cannot modify or stop safely). Once every drive reports a speed above 90 % of
the set value (0x606C, read over SDO) it prints ``spinning`` and keeps only the heartbeat going, until it is
killed or ``--lifetime-s`` has passed (so that a forgotten child ends by itself).

Exit status 0 after the lifetime, 1 if the drives could not be brought to speed (the reason on stderr).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time

import canopen
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path

MASTER_NODE = 100
SPIN_TIMEOUT_S = 10.0


def _heartbeat(network: canopen.Network, period_s: float, stop: threading.Event) -> None:
    next_s = time.monotonic()
    while not stop.is_set():
        network.send_message(0x700 + MASTER_NODE, b"\x05")
        next_s += period_s
        stop.wait(max(0.0, next_s - time.monotonic()))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fault_host_process")
    parser.add_argument("url")
    parser.add_argument("--nodes", default="1,2")
    parser.add_argument("--consumer-ms", type=int, default=200)
    parser.add_argument("--heartbeat-ms", type=int, default=20)
    parser.add_argument("--speed-rpm", type=int, default=1000)
    parser.add_argument("--lifetime-s", type=float, default=60.0)
    args = parser.parse_args(argv)
    node_ids = [int(n) for n in args.nodes.split(",")]

    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.05
    nodes = [BaseNode402(n, eds_path()) for n in node_ids]
    for node in nodes:
        node.sdo.RESPONSE_TIMEOUT = 2.0  # a real-time emulator on a loaded machine may answer late
        network.add_node(node)
    network.connect(interface="remote", channel=args.url, ignore_config=True)
    stop = threading.Event()
    beat = threading.Thread(target=_heartbeat, args=(network, args.heartbeat_ms * 1e-3, stop), daemon=True)
    beat.start()  # first, so that the consumers see the master from the moment they are armed
    try:
        for node in nodes:
            node.sdo[0x1016][1].raw = (MASTER_NODE << 16) | args.consumer_ms
            node.sdo[0x6060].raw = -2  # velocity mode
            node.sdo[0x206B].raw = 0
            node.nmt.state = "OPERATIONAL"
            node.sdo[0x6040].raw = 0x0006
            node.sdo[0x6040].raw = 0x000F
        for node in nodes:
            node.sdo[0x206B].raw = args.speed_rpm
        deadline = time.monotonic() + SPIN_TIMEOUT_S
        while not all(node.sdo[0x606C].raw >= 0.9 * args.speed_rpm for node in nodes):
            if time.monotonic() > deadline:
                speeds = [node.sdo[0x606C].raw for node in nodes]
                print(f"fault_host_process: not at speed after {SPIN_TIMEOUT_S} s: {speeds}", file=sys.stderr)
                return 1
            time.sleep(0.05)
        print("spinning", flush=True)
        time.sleep(args.lifetime_s)
        return 0
    finally:
        stop.set()
        beat.join(1.0)
        network.disconnect()


if __name__ == "__main__":
    sys.exit(main())
