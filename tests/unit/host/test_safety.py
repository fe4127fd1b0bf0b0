"""hil.host.safety: which buses count as simulated, the --allow-real-bus opt-in, current and speed limits."""

from __future__ import annotations

import doctest
import math

import pytest

import hil.host.safety as safety
from hil.bus import BusSpec, parse_bus_spec
from hil.bus.simbus import SimBus
from hil.host.safety import (
    ALLOW_REAL_BUS_FLAG,
    LimitExceeded,
    MotionLimits,
    MotionNotAllowed,
    is_simulated_bus,
    require_motion_opt_in,
)

SIMULATED = [
    "virtual:epos-hil",
    "virtual:x",
    "socketcan:vcan0",
    "socketcan:vcan12",
    "remote:ws://127.0.0.1:54701/",
    "remote:ws://127.3.4.5:1/",
    "remote:ws://localhost:54701/",
    "remote:ws://[::1]:54701/",
]
REAL = [
    "socketcan:can0",
    "socketcan:can1",
    "socketcan:slcan0",
    "socketcan:xvcan0",  # "vcan" not at the start: a real interface
    "remote:ws://192.168.1.20:54701/",
    "remote:ws://10.0.0.1:54701/",
    "remote:ws://[fe80::1]:54701/",
    "remote:ws://robot-lab:54701/",
    "remote:ws://0.0.0.0:54701/",
    "pcan:PCAN_USBBUS1",
    "kvaser:0",
    "udp_multicast:224.0.0.1",
    "garbage",
    "",
]


@pytest.mark.parametrize("text", SIMULATED)
def test_simulated_specs_as_strings_and_parsed(text: str) -> None:
    assert is_simulated_bus(text)
    assert is_simulated_bus(parse_bus_spec(text))


@pytest.mark.parametrize("text", REAL)
def test_real_or_unknown_specs_are_not_simulated(text: str) -> None:
    assert not is_simulated_bus(text)


def test_the_in_process_medium_is_simulated() -> None:
    assert is_simulated_bus(SimBus())


@pytest.mark.parametrize("thing", [None, 0, object(), b"virtual:x", BusSpec("remote", "ws://x/", host=None, port=1)])
def test_other_objects_are_taken_as_real(thing: object) -> None:
    assert not is_simulated_bus(thing)


@pytest.mark.parametrize("text", SIMULATED)
def test_opt_in_not_needed_on_a_simulated_bus(text: str) -> None:
    require_motion_opt_in(parse_bus_spec(text), allow_real=False)
    require_motion_opt_in(text, allow_real=True)


@pytest.mark.parametrize("text", ["socketcan:can0", "remote:ws://192.168.1.20:54701/", "pcan:PCAN_USBBUS1"])
def test_real_bus_refused_without_the_flag_with_a_message_naming_bus_and_flag(text: str) -> None:
    with pytest.raises(MotionNotAllowed) as info:
        require_motion_opt_in(text, allow_real=False)
    message = str(info.value)
    assert text in message
    assert ALLOW_REAL_BUS_FLAG == "--allow-real-bus" and ALLOW_REAL_BUS_FLAG in message
    require_motion_opt_in(text, allow_real=True)  # the opt-in lets it through


def test_parsed_real_spec_is_named_in_the_refusal() -> None:
    with pytest.raises(MotionNotAllowed, match="socketcan:can0"):
        require_motion_opt_in(parse_bus_spec("socketcan:can0"), allow_real=False)


def test_motion_not_allowed_is_a_runtime_error() -> None:
    assert issubclass(MotionNotAllowed, RuntimeError)
    assert issubclass(LimitExceeded, RuntimeError)


# -- MotionLimits -------------------------------------------------------------------------------------------


def test_one_current_limit_for_all_drives_clips_symmetrically() -> None:
    limits = MotionLimits(current_ma=1500, speed_rpm=3000)
    assert limits.clip_current_ma([0, 1500, -1500, 1499.5]) == ((0.0, 1500.0, -1500.0, 1499.5), False)
    assert limits.clip_current_ma([1500.001, -20000, 3]) == ((1500.0, -1500.0, 3.0), True)
    assert limits.clip_current_ma([]) == ((), False)


def test_per_drive_current_limits() -> None:
    limits = MotionLimits(current_ma=(1000, 2000, 3000), speed_rpm=5000)
    assert limits.drive_count == 3
    clipped, any_clipped = limits.clip_current_ma([2500, -2500, 2500])
    assert clipped == (1000.0, -2000.0, 2500.0) and any_clipped
    with pytest.raises(ValueError, match="2 values given for 3 drives"):
        limits.clip_current_ma([1, 2])


def test_nan_current_is_refused_naming_the_drive() -> None:
    limits = MotionLimits(current_ma=1000, speed_rpm=5000, names=("node 1", "node 2"))
    with pytest.raises(ValueError, match="node 2"):
        limits.clip_current_ma([0.0, math.nan])
    with pytest.raises(ValueError, match="node 1"):
        limits.clip_current_ma([math.inf, 0.0])


def test_speed_within_limits_passes_and_excess_names_the_drive() -> None:
    limits = MotionLimits(current_ma=1000, speed_rpm=(3000, 4000), names=("node 1", "node 2"))
    limits.check_speed_rpm([3000, -4000])  # the limits themselves are allowed
    with pytest.raises(LimitExceeded, match=r"node 2: speed -4001 rpm exceeds the limit of 4000 rpm"):
        limits.check_speed_rpm([0, -4001])
    with pytest.raises(LimitExceeded, match="node 1"):
        limits.check_speed_rpm([3000.5, 0])
    with pytest.raises(LimitExceeded, match="node 1"):
        limits.check_speed_rpm([math.nan, 0])


def test_default_names_are_drive_indices() -> None:
    limits = MotionLimits(current_ma=1000, speed_rpm=100)
    with pytest.raises(LimitExceeded, match="drive 2"):
        limits.check_speed_rpm([0, 0, 101])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"current_ma": 0, "speed_rpm": 1}, "current_ma"),
        ({"current_ma": -5, "speed_rpm": 1}, "current_ma"),
        ({"current_ma": math.nan, "speed_rpm": 1}, "current_ma"),
        ({"current_ma": 1, "speed_rpm": math.inf}, "speed_rpm"),
        ({"current_ma": True, "speed_rpm": 1}, "current_ma"),
        ({"current_ma": (), "speed_rpm": 1}, "current_ma"),
        ({"current_ma": (1, 0), "speed_rpm": 1}, r"current_ma\[1\]"),
        ({"current_ma": "10", "speed_rpm": 1}, "current_ma"),
        ({"current_ma": (1, 2), "speed_rpm": (1, 2, 3)}, "per-drive lengths differ"),
        ({"current_ma": (1, 2), "speed_rpm": 1, "names": ("a",)}, "per-drive lengths differ"),
    ],
)
def test_bad_limits_are_refused_at_construction(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MotionLimits(**kwargs)  # type: ignore[arg-type]


def test_limits_are_frozen() -> None:
    limits = MotionLimits(current_ma=[1000, 2000], speed_rpm=100)
    assert limits.current_ma == (1000.0, 2000.0)  # sequences are stored as tuples
    with pytest.raises(AttributeError):
        limits.current_ma = 5  # type: ignore[misc]


def test_module_examples_run() -> None:
    result = doctest.testmod(safety)
    assert result.attempted >= 2 and result.failed == 0
