"""The ``epos-hil`` command line: serve emulated EPOS2 drives on a CAN bus, or host a python-can-remote server.

Exit codes: 0 on success (including Ctrl-C), 2 for bad arguments or a bus or port that cannot be opened
(message on stderr, no traceback), 130 for Ctrl-C during start-up. A failure while serving (a drive's bug)
propagates with its traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import math
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from hil.bus import (
    ACCEPTED_FORMS,
    DEFAULT_REMOTE_CHANNEL,
    DEFAULT_REMOTE_PORT,
    BusSpec,
    RemoteServerThread,
    open_bus,
    parse_bus_spec,
)
from hil.scheduler import DriveLike
from hil.serve import run_realtime

__all__ = ["main", "make_drives", "parse_nodes"]

PROG = "epos-hil"
_NODE_ID_MIN = 1
_NODE_ID_MAX = 127

_BUS_HELP = "\n".join(f"  {form}" for form in ACCEPTED_FORMS)

_DESCRIPTION = f"""\
Hardware-in-the-loop emulator of Maxon EPOS2 servo drives on CAN.

Bus specs (--bus):
{_BUS_HELP}
python-can's udp_multicast interface is not supported; across processes use remote:.
Servers bind to 127.0.0.1 unless --allow-external is given (they have no authentication).

Examples:
  {PROG} demo                                   # seed 003's platform, lockstep, report in epos-hil-report/
  {PROG} demo delta --out report-delta
  {PROG} emulate --scenario rehab3 --bus remote:ws://127.0.0.1:54701/ --serve-remote
  {PROG} host --scenario rehab3 --bus remote:ws://127.0.0.1:54701/
  {PROG} commission scan --bus socketcan:can0
  {PROG} emulate --nodes 1,2,3 --bus socketcan:vcan0
  {PROG} emulate --nodes 1-3 --bus remote:ws://127.0.0.1:54701/ --serve-remote
  {PROG} remote-server --port 54701
"""


class _UsageError(Exception):
    """A bad argument or an unusable bus/port: reported on stderr with exit code 2."""


def make_drives(
    nodes: Sequence[int],
    *,
    storage_path: str | None = None,
    supply_voltage_v: float = 24.0,
    load_torque_nm: float = 0.0,
) -> list[DriveLike]:
    """Build the emulated drives, one :class:`epos.EposDrive` per node ID with its default configuration.

    Parameters
    ----------
    nodes : Sequence[int]
        Node IDs, 1..127, distinct.
    storage_path : str, optional
        Parameter file that 'save' (0x1010) writes and every reset reloads, shared by the
        nodes (one section each). Without it, saved parameters live only as long as the
        process.
    supply_voltage_v : float
        Power-stage supply of every drive.
    load_torque_nm : float
        Constant load on each free motor shaft (opposing positive motion).

    Returns
    -------
    list of DriveLike
    """
    from epos import DriveConfig, EposDrive

    from .storage import FileStorage

    config = DriveConfig(supply_voltage_v=supply_voltage_v, load_torque_nm=load_torque_nm)
    return [
        EposDrive(node_id, config, storage=None if storage_path is None else FileStorage(storage_path, node_id))
        for node_id in nodes
    ]


def parse_nodes(text: str) -> list[int]:
    """Parse a node list such as ``1,2,3`` or ``1-3,5``.

    Parameters
    ----------
    text : str
        Comma-separated node IDs or inclusive ranges ``A-B``.

    Returns
    -------
    list of int
        In the order given.

    Raises
    ------
    ValueError
        For an empty list, a non-integer, an ID outside 1..127, an empty range or a repeated ID.
    """
    nodes: list[int] = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            raise ValueError(f"bad node list {text!r}: empty entry")
        first_text, dash, last_text = item.partition("-")
        try:
            first = int(first_text)
            last = int(last_text) if dash else first
        except ValueError:
            raise ValueError(f"bad node list {text!r}: {item!r} is not a node ID or a range A-B") from None
        if last < first:
            raise ValueError(f"bad node list {text!r}: empty range {item!r}")
        for node_id in range(first, last + 1):
            if not _NODE_ID_MIN <= node_id <= _NODE_ID_MAX:
                raise ValueError(f"bad node list {text!r}: node {node_id} is outside {_NODE_ID_MIN}..{_NODE_ID_MAX}")
            if node_id in nodes:
                raise ValueError(f"bad node list {text!r}: node {node_id} appears twice")
            nodes.append(node_id)
    return nodes


def _nodes_arg(text: str) -> list[int]:
    try:
        return parse_nodes(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _bus_arg(text: str) -> BusSpec:
    try:
        return parse_bus_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _duration_arg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not 0.0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"the duration must be positive, got {text}")
    return value


def _batch_arg(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of microseconds") from None
    if not 100 <= value <= 100_000 or value % 100:
        raise argparse.ArgumentTypeError(f"the batch must be a multiple of the 100 us tick from 100 to 100000 us, got {text}")
    return value


def _float_arg(what: str, *, positive: bool) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be a number, got {text!r}") from None
        if not math.isfinite(value) or (positive and value <= 0):
            raise argparse.ArgumentTypeError(f"{what} must be {'positive' if positive else 'finite'}, got {text}")
        return value

    return parse


def _port_arg(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"the port must be 0..65535, got {value}")
    return value


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description=_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    emulate = commands.add_parser(
        "emulate",
        help="serve emulated drives on a bus until Ctrl-C or --duration",
        description="Serve emulated EPOS2 drives on a CAN bus, paced to real time, until Ctrl-C or "
        "--duration.\n\nBus specs:\n" + _BUS_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    emulate.add_argument(
        "--nodes", type=_nodes_arg, metavar="LIST", help="node IDs 1..127, e.g. 1,2,3 or 1-3 (free shafts; "
        "or give --scenario)"
    )
    emulate.add_argument(
        "--scenario", metavar="S", help="serve a scenario's machine: its drives coupled to the robot plant "
        "(a shipped name, see 'demo --list', or a .toml file); the mechanism is held until every drive is enabled"
    )
    emulate.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario key (repeatable)")
    emulate.add_argument(
        "--time-mode", choices=("realtime", "sync"), default="realtime",
        help="realtime: paced to the wall clock (default); sync: each SYNC from the host advances one "
        "communication cycle (the scenario's host.period_us), deterministic whatever the load",
    )
    emulate.add_argument("--bus", required=True, type=_bus_arg, metavar="SPEC", help="the bus (see above)")
    emulate.add_argument(
        "--duration", type=_duration_arg, metavar="SECONDS", help="stop after this much simulation time"
    )
    emulate.add_argument(
        "--batch-us", type=_batch_arg, metavar="US",
        help="in real time, how far simulation time may lead the wall clock: the ticks due run in batches of this "
        "much (default 1000: ten ticks; smaller: frames from the host stamped closer to their arrival, more "
        "wake-ups and shorter compiled stretches of ticks)",
    )  # fmt: skip
    emulate.add_argument(
        "--supply-voltage",
        type=_float_arg("the supply voltage", positive=True),
        default=24.0,
        metavar="V",
        help="power-stage supply of each drive (default 24 V)",
    )
    emulate.add_argument(
        "--load-torque",
        type=_float_arg("the load torque", positive=False),
        default=0.0,
        metavar="NM",
        help="constant load torque on each free motor shaft, N m (default 0)",
    )
    emulate.add_argument(
        "--storage",
        metavar="FILE",
        help="parameter file for 'save' (0x1010); reloaded at every reset and start (default: none, "
        "saved parameters are lost with the process)",
    )
    emulate.add_argument(
        "--serve-remote",
        action="store_true",
        help="with --bus remote:ws://HOST:PORT/, host the python-can-remote server on HOST:PORT in this "
        "process (the drives sit on its virtual channel) instead of connecting to an existing server",
    )
    emulate.add_argument(
        "--allow-external", action="store_true", help="with --serve-remote, allow a non-loopback HOST"
    )

    reproduce = commands.add_parser(
        "reproduce",
        help="reproduce a seed's own simulations offline (no CAN) and write a report with plots",
        description="Offline reproductions of the seeds' simulations, without CAN: the robot model of\n"
        "plant/ under the seed's controller, integrated at a fixed step. Each writes OUT/report.md\n"
        "(the seed's printed figures beside ours, mismatches explained), PNG plots and a JSON file.\n\n"
        "  seed003  rehabilitation platform: computed torque (integral term) and impedance control\n"
        "  seed000  Delta robot: PD computed torque on eq. 74, workspace optimisation\n"
        "  seed002  RRR arm: simulations 01-06, PD and VS-MRAC on the left inverse, Tables 7-14",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    reproduce.add_argument("seed", choices=sorted(_REPRODUCTIONS), help="which seed")
    reproduce.add_argument("--out", required=True, metavar="DIR", help="folder for the report and plots")
    reproduce.add_argument("--quick", action="store_true", help="shortened runs (for a smoke test)")

    demo = commands.add_parser(
        "demo",
        help="run a seed system end to end in one process (lockstep) and write a report folder",
        description="Run a scenario end to end in lockstep (simulated time, as fast as possible, no CAN\n"
        "hardware): the emulated EPOS2s coupled to the robot plant, the simulated 1 Mbit/s CAN medium and\n"
        "the python canopen host running the seed's control law over PDOs, all in one process. Writes a\n"
        "report folder (PNG plots, time series as CSV and npz, the CAN trace as .log and .asc, summary)\n"
        "and prints a summary; the exit status is 1 if a check of the scenario fails.\n\n"
        "Scenarios (default rehab3): " + ", ".join(_scenario_names()) + ", or a .toml file.\n"
        "'test-program' runs seed 003's test program instead (500 mA on nodes 1 and 2, free shafts; its\n"
        "options are --seconds, --load-torque, --trace).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    demo.add_argument("scenario", nargs="?", default="rehab3", metavar="SCENARIO", help="shipped name or .toml file (default rehab3)")
    demo.add_argument("--out", metavar="DIR", help="report folder (default epos-hil-report/SCENARIO)")
    demo.add_argument("--duration", type=_duration_arg, metavar="S", help="simulated seconds to run (default: the scenario's)")
    demo.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario key, TOML value (repeatable), e.g. host.gains.scale=2")
    demo.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    demo.add_argument("--list", action="store_true", help="list the shipped scenarios and exit")
    demo.add_argument("--quiet", action="store_true", help="no progress bar; print only the summary")
    demo.add_argument(
        "--seconds",
        type=_duration_arg,
        default=2.0,
        metavar="S",
        help="test-program: how long the 500 mA are imposed, whole 100 ms iterations (default %(default)s)",
    )
    demo.add_argument(
        "--load-torque",
        type=float,
        default=0.0,
        metavar="NM",
        help="test-program: constant load torque on each motor shaft, N m (default 0: free shaft)",
    )
    demo.add_argument(
        "--trace",
        metavar="FILE",
        help="test-program: write the CAN trace (.log candump, .asc, .csv, .blf, .trc)",
    )

    host = commands.add_parser(
        "host",
        help="run a scenario's host controller alone on a bus (the program for real EPOS2s)",
        description="Run the host side of a scenario on a CAN bus: configure the drives over SDO, then the\n"
        "seed's control law in the 1 kHz SYNC cycle over PDOs, exactly as against real EPOS2s.\n"
        "On a bus that is not simulated (anything but virtual, remote to 127.0.0.1, vcan*) it refuses\n"
        "to start without --allow-real-bus; the scenario's host.limits are always enforced.\n\n"
        "Bus specs:\n" + _BUS_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    host.add_argument("--scenario", required=True, metavar="S", help="shipped name or .toml file")
    host.add_argument("--bus", required=True, type=_bus_arg, metavar="SPEC", help="the bus (see above)")
    host.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario key (repeatable)")
    host.add_argument("--duration", type=_duration_arg, metavar="S", help="seconds of cyclic control (default: the scenario's)")
    host.add_argument("--time-mode", choices=("realtime", "sync"), default="realtime",
                      help="realtime: wall-clock SYNC period (default); sync: the emulator is SYNC-stepped "
                      "(epos-hil emulate --time-mode sync), the host does not wait between cycles")
    host.add_argument("--out", metavar="DIR", help="write host-summary.json/.txt and host-timeseries.npz there")
    host.add_argument("--allow-real-bus", action="store_true", help="allow motion commands on a real CAN interface")
    host.add_argument("--quiet", action="store_true", help="no progress bar")

    from .commission.cli import add_parser as add_commission_parser

    add_commission_parser(commands)

    server = commands.add_parser(
        "remote-server",
        help="host a python-can-remote server on a virtual channel",
        description="Host a python-can-remote websocket server whose clients share one python-can "
        "virtual channel, until Ctrl-C or --duration.",
    )
    server.add_argument(
        "--port", type=_port_arg, default=DEFAULT_REMOTE_PORT, help=f"TCP port (default {DEFAULT_REMOTE_PORT}; 0: any)"
    )
    server.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    server.add_argument(
        "--channel", default=DEFAULT_REMOTE_CHANNEL, metavar="NAME", help="virtual channel name (default %(default)s)"
    )
    server.add_argument("--allow-external", action="store_true", help="allow a non-loopback --host")
    server.add_argument("--duration", type=_duration_arg, metavar="SECONDS", help="stop after this many seconds")
    return parser


def _start_server(host: str, port: int, channel: str, allow_external: bool) -> RemoteServerThread:
    try:
        server = RemoteServerThread(host=host, port=port, channel=channel, allow_external=allow_external)
    except ValueError as exc:
        raise _UsageError(str(exc)) from None
    try:
        return server.start()
    except OSError as exc:
        raise _UsageError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None


def _load(name: str, overrides: Sequence[str]) -> Any:
    from .scenario import ScenarioError, load_scenario

    try:
        return load_scenario(name, overrides)
    except ScenarioError as exc:
        raise _UsageError(str(exc)) from None


def _emulate(args: argparse.Namespace) -> int:
    spec: BusSpec = args.bus
    scenario = None
    if args.scenario is not None:
        if args.nodes is not None:
            raise _UsageError("give --nodes or --scenario, not both (the scenario names its nodes)")
        scenario = _load(args.scenario, args.set)
        nodes: list[int] = list(scenario.drives.nodes)
    elif args.nodes is None:
        raise _UsageError("give --nodes LIST (free shafts) or --scenario S (a machine)")
    else:
        if args.set:
            raise _UsageError("--set needs --scenario")
        if args.time_mode != "realtime":
            raise _UsageError("--time-mode sync needs --scenario (its host.period_us is the cycle)")
        nodes = args.nodes
    if args.batch_us is not None and args.time_mode != "realtime":
        raise _UsageError("--batch-us applies in real time only (--time-mode sync steps by SYNC)")
    if args.serve_remote and spec.kind != "remote":
        raise _UsageError("--serve-remote needs --bus remote:ws://HOST:PORT/")
    if args.allow_external and not args.serve_remote:
        raise _UsageError("--allow-external only applies with --serve-remote")
    if scenario is None:
        try:
            drives = make_drives(
                nodes,
                storage_path=args.storage,
                supply_voltage_v=args.supply_voltage,
                load_torque_nm=args.load_torque,
            )
        except ValueError as exc:
            raise _UsageError(f"cannot build the drives: {exc}") from None

    server: RemoteServerThread | None = None
    if args.serve_remote:
        assert spec.host is not None and spec.port is not None
        server = _start_server(spec.host, spec.port, DEFAULT_REMOTE_CHANNEL, args.allow_external)
        attach = BusSpec("virtual", server.channel)
        where = f"remote server {server.url} (hosted here)"
    else:
        attach = spec
        where = str(spec)
    try:
        try:
            bus = open_bus(attach)
        except Exception as exc:  # python-can raises CanError, OSError or interface-specific errors
            raise _UsageError(f"cannot open bus {attach}: {exc}") from None
        freezing = False
        try:
            if scenario is None:
                # The free drives' compiled quiet ticks load once per process (about a second, hil.free_quiet): before
                # saying "emulating", so that the loop neither runs late meanwhile nor keeps a host waiting then.
                from .free_quiet import FreeQuietGroup

                group = FreeQuietGroup.for_drives(drives)
                if group is not None:
                    group.wait_ready()
            node_text = ",".join(str(n) for n in nodes)
            what = f"scenario {scenario.name} ({args.time_mode})" if scenario is not None else "free shafts"
            # Everything made so far (the modules, numba's compiled kernels, the drives) lives as long as the loop: kept
            # out of the garbage collector's passes while it runs, which would otherwise walk it all in the middle of
            # the paced loop (about 3x fewer overruns in bench/realtime_remote.py). Before saying "emulating" (the
            # collection takes tens of milliseconds); the command's own choice, undone when the loop ends (and left to
            # a caller that froze objects itself); hil.serve, a library, leaves the collector alone.
            freezing = gc.get_freeze_count() == 0
            if freezing:
                gc.collect()
                gc.freeze()
            announce = f"{PROG}: emulating node(s) {node_text} on {where}, {what}; Ctrl-C to stop"
            if scenario is not None:
                from .scenario.commands import emulate as emulate_scenario

                # Said once the machine is built and its loop is about to run, as for free shafts below.
                stats = emulate_scenario(
                    scenario, bus, time_mode=args.time_mode, duration_s=args.duration, batch_us=args.batch_us,
                    on_ready=lambda: print(announce, flush=True),
                )  # fmt: skip
                if stats.get("error") is not None:
                    print(f"{PROG}: stopped at sim time {stats['now_us'] * 1e-6:.6f} s: the machine failed "
                          "(see above)", file=sys.stderr, flush=True)  # fmt: skip
                    return 1
                if args.time_mode == "sync":
                    print(f"{PROG}: stopped at sim time {stats.get('now_us', 0) * 1e-6:.6f} s"
                          f"{' (interrupted)' if stats.get('interrupted') else ''} after "
                          f"{stats.get('syncs', 'the')} SYNC cycles", flush=True)  # fmt: skip
                    return 0
            else:
                # Said once the loop is built, where Ctrl-C (or SIGTERM) already ends it with the summary.
                stats = run_realtime(
                    bus, drives, duration_s=args.duration, batch_us=args.batch_us or 1000,
                    on_ready=lambda: print(announce, flush=True),
                )  # fmt: skip
        finally:
            if freezing:
                gc.unfreeze()
            bus.shutdown()
    finally:
        if server is not None:
            server.stop()
    print(
        f"{PROG}: stopped at sim time {stats['now_us'] * 1e-6:.6f} s"
        f"{' (interrupted)' if stats['interrupted'] else ''}: "
        f"frames in {stats['frames_in']}, out {stats['frames_out']}, "
        f"send errors {stats['send_errors']}, overruns {stats['overruns']} "
        f"(max lateness {stats['max_lateness_us'] / 1000:.3f} ms)",
        flush=True,
    )
    return 0


_REPRODUCTIONS = {"seed000": "hil.reproduce.seed000", "seed002": "hil.reproduce.seed002", "seed003": "hil.reproduce.seed003"}


def _reproduce(args: argparse.Namespace) -> int:
    import importlib
    from pathlib import Path

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise _UsageError(f"--out {out} exists and is not a folder")
    module = importlib.import_module(_REPRODUCTIONS[args.seed])
    report = module.run(out, quick=args.quick)
    print(f"{PROG}: {args.seed} reproduction written to {report}", flush=True)
    return 0


def _scenario_names() -> list[str]:
    from .scenario import list_scenarios

    return list_scenarios()


def _demo(args: argparse.Namespace) -> int:
    if args.list:
        from .scenario import load_scenario

        for name in _scenario_names():
            print(f"{name:18} {load_scenario(name).title}")
        print(f"{'test-program':18} seed 003's test program: 500 mA on nodes 1 and 2, free shafts")
        return 0
    if args.scenario == "test-program":
        return _test_program(args)
    if args.trace is not None or args.load_torque != 0.0 or args.seconds != 2.0:
        raise _UsageError("--seconds, --load-torque and --trace belong to 'demo test-program'; a scenario writes "
                          "its trace into the report folder")  # fmt: skip
    scenario = _load(args.scenario, args.set)
    from pathlib import Path

    from .scenario.commands import demo

    out = Path(args.out) if args.out is not None else Path("epos-hil-report") / scenario.name
    if out.exists() and not out.is_dir():
        raise _UsageError(f"--out {out} exists and is not a folder")
    try:
        result, _ = demo(scenario, out, duration_s=args.duration, plots=not args.no_plots, quiet=args.quiet)
    except OSError as exc:
        raise _UsageError(f"cannot write the report to {out}: {exc.strerror or exc}") from None
    return 0 if result.passed else 1


def _host(args: argparse.Namespace) -> int:
    scenario = _load(args.scenario, args.set)
    from .host.safety import LimitExceeded, MotionNotAllowed
    from .scenario.commands import ProgressBar, host

    bar = None if args.quiet else ProgressBar(scenario.name, period_s=scenario.host.period_us * 1e-6)
    try:
        summary = host(
            scenario, args.bus, allow_real_bus=args.allow_real_bus, time_mode=args.time_mode,
            duration_s=args.duration, out_dir=args.out, progress=bar,
        )  # fmt: skip
    except MotionNotAllowed as exc:
        raise _UsageError(str(exc)) from None
    except LimitExceeded as exc:
        print(f"{PROG}: stopped: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        raise _UsageError(f"cannot use bus {args.bus}: {exc.strerror or exc}") from None
    return 0 if not summary.get("error") else 1


def _test_program(args: argparse.Namespace) -> int:
    from .demo import check_trace_suffix, iterations_for, run_demo, summary_line

    try:
        iterations_for(args.seconds)
        if args.trace is not None:
            check_trace_suffix(args.trace)
    except ValueError as exc:
        raise _UsageError(str(exc)) from None
    if not math.isfinite(args.load_torque):
        raise _UsageError(f"--load-torque must be a finite number of N m, got {args.load_torque}")
    try:
        result = run_demo(
            seconds=args.seconds,
            load_torque_nm=args.load_torque,
            trace_path=args.trace,
            out=None if args.quiet else sys.stdout,
        )
    except OSError as exc:
        raise _UsageError(f"cannot write the trace {args.trace}: {exc.strerror or exc}") from None
    if args.quiet:
        print(summary_line(result))
    return 0


def _remote_server(args: argparse.Namespace) -> int:
    server = _start_server(args.host, args.port, args.channel, args.allow_external)
    try:
        print(f"{PROG}: python-can-remote server on {server.url}, virtual channel {server.channel!r}; "
              "Ctrl-C to stop", flush=True)
        stop = threading.Event()
        try:
            if args.duration is not None:
                stop.wait(args.duration)
            else:
                while not stop.wait(0.5):
                    pass
        except KeyboardInterrupt:
            pass
    finally:
        server.stop()
    print(f"{PROG}: server stopped", flush=True)
    return 0


@contextlib.contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """While a command runs, SIGTERM stops it as Ctrl-C does (a ``KeyboardInterrupt`` in the main thread).

    ``kill PID``, a service manager's stop, or a script's ``kill -TERM``: the command ends the way Ctrl-C ends it
    (``emulate`` prints its summary and saves nothing half-written, ``host`` sends 0 mA and disables the drives),
    not abruptly. It matters for a command started in the background by a shell without job control, which
    starts it with SIGINT ignored, so that Ctrl-C's signal cannot stop it at all. The previous handler comes back
    afterwards; outside the main thread (where Python allows no handler) nothing changes.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``epos-hil`` command line.

    Parameters
    ----------
    argv : Sequence[str], optional
        Arguments without the program name (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: 0 on success, 2 for a usage error (message on stderr), 130 for Ctrl-C (or SIGTERM) during
        start-up.
    """
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2), already printed
        return exc.code if isinstance(exc.code, int) else 2
    with _terminate_as_interrupt():
        return _run_command(args)


def _run_command(args: argparse.Namespace) -> int:
    """The command ``args`` names, with its usage errors and Ctrl-C turned into exit codes."""
    try:
        if args.command == "emulate":
            return _emulate(args)
        if args.command == "demo":
            return _demo(args)
        if args.command == "host":
            return _host(args)
        if args.command == "commission":
            from .commission.cli import run as run_commission

            return run_commission(args)
        if args.command == "reproduce":
            return _reproduce(args)
        return _remote_server(args)
    except _UsageError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
