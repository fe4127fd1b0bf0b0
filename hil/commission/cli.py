"""``epos-hil commission``: scan, export, download, derive, test, twin (docs/commissioning.md).

:func:`add_parser` adds the ``commission`` command to an argparse sub-parser set; :func:`run` runs the parsed
arguments and returns the exit status: 0 done (every check passed), 1 a check failed, a drive refused or the
user interrupted (the drives are stopped first), 2 a usage error (a bad file, a bus that may be real without
``--allow-real-bus``), each with a one-line message on stderr and no traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, TextIO

__all__ = ["add_parser", "main", "run"]

PROG = "epos-hil commission"
TESTS = ("current-step", "velocity-step", "sweep", "heartbeat-loss")


class UsageError(Exception):
    """Exit status 2."""


def _nodes(text: str) -> list[int]:
    nodes: list[int] = []
    for item in text.split(","):
        first, dash, last = item.strip().partition("-")
        try:
            a = int(first)
            b = int(last) if dash else a
        except ValueError:
            raise argparse.ArgumentTypeError(f"bad node list {text!r}: {item!r} is not a node ID or a range A-B") from None
        if b < a or a < 1 or b > 127:
            raise argparse.ArgumentTypeError(f"bad node list {text!r}: node IDs are 1..127, ranges A-B with A <= B")
        nodes += [n for n in range(a, b + 1) if n not in nodes]
    return nodes


def _node(text: str) -> int:
    nodes = _nodes(text)
    if len(nodes) != 1:
        raise argparse.ArgumentTypeError(f"give one node ID, got {text!r}")
    return nodes[0]


def _bus(text: str) -> Any:
    from ..bus.factory import parse_bus_spec

    try:
        return parse_bus_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive(kind: type) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value

    return parse


def _add_bus(p: argparse.ArgumentParser, *, motion: bool) -> None:
    p.add_argument("--bus", type=_bus, required=True, metavar="SPEC",
                   help="virtual:CHANNEL, socketcan:IFACE or remote:ws://HOST:PORT/")  # fmt: skip
    p.add_argument("--sdo-timeout", type=_positive(float), default=None, metavar="S", help="SDO response time-out (s)")
    if motion:
        p.add_argument("--allow-real-bus", action="store_true", help="allow motion on a bus that is not simulated")
        p.add_argument("--current-limit-ma", type=_positive(float), required=True, help="largest current (mA); the test stops beyond it")
        p.add_argument("--speed-limit-rpm", type=_positive(float), required=True, help="largest motor speed (rpm); the test stops beyond it")
        p.add_argument("--out", type=Path, default=None, help="report folder")


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``commission`` and its sub-commands to ``subparsers`` (from ``parser.add_subparsers()``)."""
    parser = subparsers.add_parser("commission", help="commission real EPOS2s: scan, parameter sets (DCF), guided tests, twin check",
                                   description=__doc__.split("\n\n")[0].replace("``", ""))  # fmt: skip
    sub = parser.add_subparsers(dest="commission_command", metavar="COMMAND", required=True)

    p = sub.add_parser("scan", help="find the nodes on a bus: identity, versions, NMT state, errors")
    _add_bus(p, motion=False)
    p.add_argument("--nodes", type=_nodes, default=list(range(1, 128)), help="node IDs to try (default 1-127)")
    p.add_argument("--listen-ms", type=_positive(int), default=50, help="how long to listen after the requests")
    p.add_argument("--json", type=Path, default=None, help="also write the scan as JSON")

    p = sub.add_parser("export", help="read a drive's whole configuration into a DCF")
    _add_bus(p, motion=False)
    p.add_argument("--node", type=_node, required=True)
    p.add_argument("--out", type=Path, required=True, help="the DCF to write")

    p = sub.add_parser("download", help="write a DCF to a drive, read every value back, print what changed")
    _add_bus(p, motion=False)
    p.add_argument("--node", type=_node, default=None, help="default: the DCF's NodeID")
    p.add_argument("--dcf", type=Path, required=True)
    p.add_argument("--store", action="store_true", help="then store the parameters in the drive (0x1010 'save')")

    p = sub.add_parser("derive", help="derive a drive's DCF from a scenario (motor, encoder, gains, limits, PDOs)")
    p.add_argument("--scenario", default="rehab3", help="a shipped scenario name or a .toml file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--node", type=_node, required=True)
    p.add_argument("--out", type=Path, required=True, help="the DCF to write")

    p = sub.add_parser("test", help="a guided test: current-step | velocity-step | sweep | heartbeat-loss")
    p.add_argument("test", choices=TESTS)
    _add_bus(p, motion=True)
    p.add_argument("--node", type=_nodes, required=True, help="the drive (heartbeat-loss: a list, e.g. 1-3)")
    p.add_argument("--step-ma", type=int, default=1000, help="current-step: the step (mA)")
    p.add_argument("--period-us", type=_positive(int), default=None, help="SYNC period (default 100 us current step, 1000 us others)")
    p.add_argument("--speed-rpm", type=int, default=None, help="velocity-step / sweep / heartbeat-loss speed (rpm)")
    p.add_argument("--acceleration-rpm-s", type=_positive(int), default=None)
    p.add_argument("--low-qc", type=int, default=None, help="sweep: the joint's low end (qc of 0x6064)")
    p.add_argument("--high-qc", type=int, default=None, help="sweep: the joint's high end (qc)")
    p.add_argument("--consumer-ms", type=_positive(int), default=50, help="heartbeat-loss: 0x1016 consumer time")
    p.add_argument("--heartbeat-ms", type=_positive(int), default=20, help="heartbeat-loss: the host's heartbeat period")
    p.add_argument("--host-node", type=_node, default=100, help="heartbeat-loss: the host's node ID")

    p = sub.add_parser("twin", help="the same tests on the machine and on the emulator from the same DCF; fit R, L, J, b")
    _add_bus(p, motion=True)
    p.add_argument("--node", type=_node, required=True)
    p.add_argument("--dcf", type=Path, required=True)
    p.add_argument("--scenario", default="rehab3")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--no-download", action="store_true", help="do not download the DCF to the machine first")
    return parser


@contextmanager
def _network(args: argparse.Namespace) -> Iterator[Any]:
    from ..bus.factory import open_bus
    from ..host.session import network_on_bus

    try:
        bus = open_bus(args.bus)
    except Exception as exc:  # noqa: BLE001 - python-can raises many kinds; the message is what matters
        raise RuntimeError(f"cannot open bus {args.bus}: {exc}") from None
    network = network_on_bus(bus)
    try:
        yield network
    finally:
        network.disconnect()
        bus.shutdown()


def _add_nodes(network: Any, node_ids: Sequence[int], args: argparse.Namespace) -> list[Any]:
    from ..host.session import add_epos2_nodes

    return add_epos2_nodes(network, [n for n in node_ids if n not in network.nodes], sdo_timeout_s=args.sdo_timeout)


def _limits(args: argparse.Namespace) -> Any:
    from ..host.safety import MotionLimits

    return MotionLimits(current_ma=args.current_limit_ma, speed_rpm=args.speed_limit_rpm)


def _scan(args: argparse.Namespace, out: TextIO) -> int:
    from .scan import format_table, reports_json, scan

    with _network(args) as network:
        reports = scan(network, args.nodes, listen_us=args.listen_ms * 1000, sdo_timeout_s=args.sdo_timeout)
    print(format_table(reports), file=out)
    if args.json is not None:
        args.json.write_text(reports_json(reports) + "\n", encoding="utf-8")
    return 0 if reports and all(r.ok for r in reports) else 1


def _export(args: argparse.Namespace, out: TextIO) -> int:
    from . import dcf

    with _network(args) as network:
        node = _add_nodes(network, [args.node], args)[0]
        pset = dcf.export_set(node)
    dcf.write_dcf(pset, args.out)
    print(f"node {args.node}: {len(pset.values)} objects exported to {args.out}", file=out)
    return 0


def _download(args: argparse.Namespace, out: TextIO) -> int:
    from . import dcf

    pset = dcf.read_dcf(args.dcf)
    node_id = args.node or pset.node_id
    with _network(args) as network:
        node = _add_nodes(network, [node_id], args)[0]
        result = dcf.download_set(node, dcf.ParameterSet(node_id, pset.values, pset.description), source=str(args.dcf))
        print(result, file=out)
        if args.store:
            dcf.store_set(node)
            print(f"node {node_id}: parameters stored (0x1010:01 'save')", file=out)
    return 0


def _derive(args: argparse.Namespace, out: TextIO) -> int:
    from ..scenario.schema import load_scenario
    from . import dcf

    scenario = load_scenario(args.scenario, args.overrides)
    try:
        pset = dcf.derive_set(scenario, args.node)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    dcf.write_dcf(pset, args.out)
    print(f"{pset.description}: {len(pset.values)} objects written to {args.out}", file=out)
    return 0


def _test(args: argparse.Namespace, out: TextIO) -> int:
    from . import guided

    common = {"limits": _limits(args), "bus": args.bus, "allow_real_bus": args.allow_real_bus,
              "out": args.out or Path(f"commission-report/{args.test}")}  # fmt: skip
    if args.test != "heartbeat-loss" and len(args.node) != 1:
        raise UsageError(f"{args.test} runs on one drive, got --node {','.join(map(str, args.node))}")
    optional = {"period_us": args.period_us, "speed_rpm": args.speed_rpm, "acceleration_rpm_s": args.acceleration_rpm_s}
    optional = {k: v for k, v in optional.items() if v is not None}
    with _network(args) as network:
        _add_nodes(network, args.node, args)
        if args.test == "current-step":
            optional.pop("speed_rpm", None)
            optional.pop("acceleration_rpm_s", None)
            result = guided.current_step(network, args.node[0], step_ma=args.step_ma, **common, **optional)
        elif args.test == "velocity-step":
            result = guided.velocity_step(network, args.node[0], **common, **optional)
        elif args.test == "sweep":
            if args.low_qc is None or args.high_qc is None:
                raise UsageError("sweep needs the joint's range: --low-qc and --high-qc (quadcounts of 0x6064)")
            result = guided.position_sweep(network, args.node[0], low_qc=args.low_qc, high_qc=args.high_qc, **common, **optional)
        else:
            optional.pop("acceleration_rpm_s", None)
            result = guided.heartbeat_loss(network, args.node, consumer_ms=args.consumer_ms, heartbeat_ms=args.heartbeat_ms,
                                           host_node_id=args.host_node, **common, **optional)  # fmt: skip
    print(result.text(), file=out)
    print(f"report: {result.report_dir}", file=out)
    return 0 if result.passed else 1


def _twin(args: argparse.Namespace, out: TextIO) -> int:
    from ..scenario.schema import load_scenario
    from . import dcf, twin

    scenario = load_scenario(args.scenario, args.overrides)
    pset = dcf.read_dcf(args.dcf)
    with _network(args) as network:
        _add_nodes(network, [args.node], args)
        result = twin.twin_check(network, args.node, scenario=scenario, parameter_set=pset, limits=_limits(args), bus=args.bus,
                                 allow_real_bus=args.allow_real_bus, out=args.out or Path("commission-report/twin"),
                                 download_to_machine=not args.no_download)  # fmt: skip
    print(result.text(), file=out)
    return 0 if result.passed else 1


_COMMANDS: dict[str, Callable[[argparse.Namespace, TextIO], int]] = {
    "scan": _scan, "export": _export, "download": _download, "derive": _derive, "test": _test, "twin": _twin,
}  # fmt: skip


def run(args: argparse.Namespace, *, out: TextIO | None = None, err: TextIO | None = None) -> int:
    """Run a parsed ``commission`` command; 0 ok, 1 failed check / drive error / interrupted, 2 usage error."""
    from ..host.epos2 import Epos2Error
    from ..host.safety import MotionNotAllowed, require_motion_opt_in
    from ..scenario.schema import ScenarioError
    from .dcf import DcfError

    out = out or sys.stdout
    err = err or sys.stderr

    def fail(code: int, message: str) -> int:
        print(f"{PROG}: error: {message}", file=err)
        return code

    command = _COMMANDS.get(getattr(args, "commission_command", None) or "")
    if command is None:
        return fail(2, "give a command: scan, export, download, derive, test or twin")
    try:
        if hasattr(args, "allow_real_bus"):
            require_motion_opt_in(args.bus, args.allow_real_bus)  # before the bus is even opened
        return command(args, out)
    except KeyboardInterrupt:
        return fail(1, "interrupted: the drives were stopped (set value 0, Disable Voltage)")
    except (MotionNotAllowed, UsageError, DcfError, ScenarioError, ValueError) as exc:
        return fail(2, str(exc))
    except (Epos2Error, RuntimeError, OSError) as exc:
        return fail(1, str(exc))


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry (``python -m hil.commission.cli commission ...``) until the main CLI wires it."""
    parser = argparse.ArgumentParser(prog="epos-hil")
    add_parser(parser.add_subparsers(dest="command", required=True))
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
