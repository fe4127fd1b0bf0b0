"""Real time against an external host process over python-can-remote (or SocketCAN): 3 drives, 1 kHz SYNC.

The emulator is the CLI in a subprocess, as a user starts it::

    python -m hil.cli emulate --nodes 1,2,3 --bus remote:ws://127.0.0.1:PORT/ --serve-remote --duration D

(free shafts; the process hosts the python-can-remote server, bound to 127.0.0.1 only). This process is the
host: a python canopen ``Network`` on ``interface='remote'``. With ``--bus socketcan:vcan0`` both are on that
SocketCAN interface instead (``emulate --bus socketcan:vcan0``, ``interface='socketcan'``): on this project's
machines only inside the QEMU guest of ``run-in-vcan-vm.sh``, where Python runs 10-30 times slower. It maps TxPDO1 of every drive to 0x6041 + 0x6064
(synchronous, the other TxPDOs off), starts the nodes, and then:

1. runs an *empty* pacing loop for ``--seconds``: sleep to every 1 ms slot on ``time.perf_counter``, do
   nothing (the emulator process runs meanwhile): the misses the operating system alone causes here;
2. runs the same loop sending a SYNC at every slot, for ``--seconds``; the notifier thread stamps every
   TxPDO1 on arrival. The ``n``-th TxPDO1 of a node answers the ``n``-th SYNC (one per SYNC, in order).

Figures: ``empty_missed`` / ``sync_missed``: slots the loop started more than half a period late;
``reply_late``: cycles whose three TxPDOs had not all arrived when the next SYNC was due; ``lost``: SYNCs
without three answers at all (0.5 s after the last); the SYNC-to-last-TxPDO latency p50 / p99 / max; and the
emulator's own overrun count from its summary line.

Everything is bounded: the emulator stops by itself after ``D = seconds * 2 + 30`` s of simulated time; when
this script is done it sends it SIGTERM (which ``epos-hil`` handles as Ctrl-C: the summary line comes, even where
the script runs in a background job, whose commands start with SIGINT ignored), waits at most 10 s, then kills
it by its pid. Only that process is stopped.

Run: ``.venv/bin/python bench/realtime_remote.py [--seconds 60] [--bus remote|socketcan:IFACE] [--batch-us US]``
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import _common  # noqa: F401  (sets the import path)
import canopen
import numpy as np
from _common import ROOT, machine, result_line

from canopen_dict import eds_path

NODES = (1, 2, 3)
PERIOD_S = 1e-3
START_TIMEOUT_S = 120.0  # the emulator starting (imports); far slower in the VM
STOP_TIMEOUT_S = 10.0
DRAIN_S = 0.5
SUMMARY = re.compile(r"overruns (?P<overruns>\d+) \(max lateness (?P<late>[\d.]+) ms\)")


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class EmulatorProcess:
    """``python -m hil.cli emulate ...`` in a subprocess; stdout collected by a thread."""

    def __init__(self, bus_args: list[str], duration_s: float) -> None:
        args = [sys.executable, "-m", "hil.cli", "emulate", "--nodes", ",".join(map(str, NODES)),
                *bus_args, "--duration", f"{duration_s:g}"]
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self.proc = subprocess.Popen(
            args, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()

    def wait_for(self, text: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for line in self.lines:
                    if text in line:
                        return line
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self.proc.poll() is not None:
                    raise RuntimeError(f"emulator: no {text!r} within {timeout_s} s; output {self.lines}")
                self._cond.wait(min(remaining, 0.2))

    def stop(self) -> None:
        """SIGTERM (Ctrl-C's stop, for epos-hil), a bounded wait, then kill: only this process, by its pid."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(STOP_TIMEOUT_S)
        self._reader.join(STOP_TIMEOUT_S)


def pace(seconds: float, action: object | None) -> tuple[list[float], int]:
    """Sleep to every 1 ms slot for ``seconds``; call ``action()`` there. Returns the start times and the misses."""
    cycles = int(round(seconds / PERIOD_S))
    starts = []
    missed = 0
    t0 = time.perf_counter() + 0.01
    for k in range(cycles):
        slot = t0 + k * PERIOD_S
        delay = slot - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        now = time.perf_counter()
        if now - slot > 0.5 * PERIOD_S:
            missed += 1
        if action is not None:
            action()  # type: ignore[operator]
            starts.append(time.perf_counter())
        else:
            starts.append(now)
    return starts, missed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="seconds of each loop (default 60)")
    parser.add_argument(
        "--bus", default="remote", metavar="remote|socketcan:IFACE",
        help="remote (default): python-can-remote hosted by the emulator on 127.0.0.1; socketcan:IFACE: both "
        "processes on that SocketCAN interface, e.g. socketcan:vcan0 (in the VM of run-in-vcan-vm.sh)",
    )  # fmt: skip
    parser.add_argument("--batch-us", type=int, metavar="US", help="passed to the emulator (emulate --batch-us; its default 1000)")
    args = parser.parse_args()
    if not args.seconds > 0:
        parser.error("--seconds must be positive")
    if args.bus == "remote":
        url = f"ws://127.0.0.1:{free_port()}/"
        bus_args = ["--bus", f"remote:{url}", "--serve-remote"]
        connect = {"interface": "remote", "channel": url}
        transport = "python-can-remote"
    elif args.bus.startswith("socketcan:") and len(args.bus) > len("socketcan:"):
        iface = args.bus.partition(":")[2]
        bus_args = ["--bus", args.bus]
        connect = {"interface": "socketcan", "channel": iface}
        transport = f"SocketCAN {iface}"
    else:
        parser.error(f"--bus must be remote or socketcan:IFACE, not {args.bus!r}")
    print(f"real time over {transport}, 3 drives, host SYNC at 1 kHz for {args.seconds} s; {machine()}")
    if args.batch_us is not None:
        bus_args += ["--batch-us", str(args.batch_us)]
    emulator = EmulatorProcess(bus_args, 2 * args.seconds + 30.0)
    network: canopen.Network | None = None
    try:
        emulator.wait_for("emulating", START_TIMEOUT_S)
        network = canopen.Network()
        network.NOTIFIER_CYCLE = 0.05  # bounds disconnect()
        network.connect(ignore_config=True, **connect)
        arrivals: dict[int, list[float]] = {n: [] for n in NODES}
        recording = threading.Event()

        def on_tpdo(can_id: int, _data: bytearray, _timestamp: float) -> None:
            if recording.is_set():
                arrivals[can_id - 0x180].append(time.perf_counter())

        for n in NODES:
            node = network.add_node(canopen.RemoteNode(n, eds_path()))
            node.nmt.state = "PRE-OPERATIONAL"
            node.tpdo.read()
            for i, tpdo in node.tpdo.map.items():
                if i == 1:
                    tpdo.clear()
                    tpdo.add_variable(0x6041)
                    tpdo.add_variable(0x6064)
                    tpdo.trans_type = 1
                    tpdo.enabled = True
                else:
                    tpdo.enabled = False
            node.tpdo.save()
            network.subscribe(0x180 + n, on_tpdo)
        for n in NODES:
            network[n].nmt.state = "OPERATIONAL"
        time.sleep(0.1)

        _, empty_missed = pace(args.seconds, None)
        print(f"  empty pacing loop: {empty_missed} of {int(args.seconds / PERIOD_S)} slots missed")

        recording.set()
        syncs, sync_missed = pace(args.seconds, network.sync.transmit)
        time.sleep(DRAIN_S)
        recording.clear()
    finally:
        if network is not None:
            network.disconnect()  # before the server goes away (python-can-remote's shutdown may raise then)
        emulator.stop()
    summary = SUMMARY.search(emulator.lines[-1]) if emulator.lines else None
    overruns = int(summary["overruns"]) if summary else -1
    n = len(syncs)
    answered = min(len(a) for a in arrivals.values())
    last = np.max([np.array(arrivals[node][:answered]) for node in NODES], axis=0) if answered else np.array([])
    sent = np.array(syncs[:answered])
    latency_ms = (last - sent) * 1e3
    next_sync = np.array(syncs[1 : answered + 1] + ([syncs[-1] + PERIOD_S] if answered == n else []))
    reply_late = int(np.sum(last[: len(next_sync)] > next_sync)) if answered else 0
    lost = n - answered
    p50, p99, worst = (np.percentile(latency_ms, [50, 99]).tolist() + [float(latency_ms.max())]) if answered else (0.0, 0.0, 0.0)
    print(f"  SYNC loop: {sync_missed} of {n} slots missed, {reply_late} cycles answered after the next SYNC, "
          f"{lost} unanswered; SYNC-to-last-TxPDO p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {worst:.3f} ms")
    print(f"  emulator: {emulator.lines[-1] if emulator.lines else '(no output)'}")
    print(result_line(
        "realtime_remote", bus=args.bus, batch_us=args.batch_us or 1000, seconds=args.seconds, cycles=n, empty_missed=empty_missed, sync_missed=sync_missed,
        reply_late=reply_late, lost=lost, latency_p50_ms=p50, latency_p99_ms=p99, latency_max_ms=worst,
        emulator_overruns=overruns,
    ))  # fmt: skip


if __name__ == "__main__":
    main()
