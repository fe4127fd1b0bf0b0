"""The emulated EPOS2: CiA 301 services, CiA 402 device control, current loop and motor.

:class:`EposDrive` is sans-I/O (DESIGN section 4): ``receive(frame)`` latches a frame,
``advance(now_us)`` does the work due up to ``now_us`` in 100 us ticks and returns the
frames to send, ``next_deadline_us()`` says when it next needs to run.

Order of work in one tick at time t (fixed, so runs are reproducible):

1. power-on or a pending NMT reset: reload parameters, send the boot-up frame;
2. frames received with a timestamp <= t, in arrival order: NMT commands, SYNC (which
   applies synchronous RxPDO data and samples synchronous TxPDOs), RxPDOs, SDO requests,
   guarding RTRs and other nodes' heartbeats are latched or carried out; an NMT command is
   carried out at its place, after the SDO server has answered the requests latched before it
   (in the NMT state they came in);
3. the SDO server answers the requests (so an SDO write takes effect in this tick);
4. NMT commands are carried out;
5. the CiA 402 state machine applies the latest controlword;
6. the current loop (every tick, 10 kHz): demand -> PI -> power stage -> motor, which
   moves the free shaft one exact step; the demand is 0x2030 in current mode (Operation
   Enabled), else the one the 1 kHz regulators computed last; the free shaft is held at its end stops
   (``DriveConfig.switches``) and the winding current is checked against the over-current trip;
   -- the mechanical port: with an external shaft (below) the tick pauses here --
7. at whole milliseconds, the 1 kHz tasks: the encoder is sampled (the shaft as it is after
   step 6) and the velocity measured; the supply voltage is checked against its window and the
   digital inputs (home and limit switches) are sampled; then the operation mode (or the quick-stop
   ramp) computes its demand (homing and interpolated position included), the position PID or
   velocity PI turns it into a current demand, and the following error, the software position limits
   and the limit switches are checked. That demand is used by the current loop from the next
   tick on: the 1 kHz loops sample and act at t + 100 us with no computation delay, and
   hold the current demand for 10 current-loop samples (docs/modes.md);
8. asynchronous RxPDOs are applied (they reach the state machine in the next tick),
   event-driven TxPDOs are sampled and sent, then EMCY, heartbeat and guarding answers.

The mechanical port (STYLE 4.1, P5; docs/cosim.md). By default the motor turns a free shaft of
its own (rotor inertia and ``DriveConfig.load_torque_nm``). :meth:`EposDrive.attach_shaft` hands
the shaft to an external mechanical model instead (a plant through a transmission,
:mod:`hil.cosim`): then step 6 integrates only the winding, with the shaft speed held over the
tick (exact for that zero-order hold), and :attr:`EposDrive.motor_torque_nm` is the mean
``k_t i`` over the tick; the shaft's angle and speed come from :meth:`EposDrive.set_shaft_state`,
and the rotor's inertia and friction belong to the external model. To keep the order above,
a co-simulation runs a tick in two halves: :meth:`EposDrive.advance_to_port` (steps 1-6), then
the mechanics moves the shaft to t + 100 us and sets its state, then
:meth:`EposDrive.finish_tick` (steps 7-8), so the 1 kHz tasks see the shaft after the tick as
they do with the free shaft. :meth:`EposDrive.advance` runs whole ticks, with the shaft state as
it was last set.

The cost of a tick (issue #7; ``bench/drive_tick.py`` measures it). The current loop and the motor
step run in every tick; the rest is skipped on the ticks where nothing can change it, with results
bit for bit those of doing all of it every tick: the stored values the tick reads (0x6060, 0x2030,
0x6410, 0x1005) are cached and re-read only when ``ObjectStore.revision`` says the store changed;
the state machine runs only when :meth:`DeviceStateMachine.settled` says it has work (a controlword
to apply, a timed step due, a ramp or a fault reaction in progress); the SDO server, NMT, guarding,
the heartbeat consumer and producer and EMCY are called only when they have a request, a command,
a deadline due or a frame waiting; the PDO service keeps its identifier lookups, its synchronous and
event-driven TPDO lists and each mapping's layout from the last configuration. Enum members and flag
bits used on these paths are module constants (reading a member through its class, or IntFlag
arithmetic, costs about a microsecond on Python 3.11). The frame path (in a host's cycle a SYNC, an
RxPDO and the other drives' TxPDOs each millisecond): a frame on none of the fixed identifiers (NMT,
error control, SDO) skips their checks with one set look-up, and one of no service of the drive is
counted and dropped after the SYNC comparison; a PDO is packed or unpacked with one ``struct`` call
(the bytes of ``int.to_bytes`` / ``int.from_bytes``; each field is still range-checked, validated and
written in turn, a refused one dropped), its mapped values read through functions bound once per set of
readers (``ObjectStore.value_getter``); the cached stored values are read in one call
(``ObjectStore.stored_reader``) and converted again only when they changed (0x2030 alone when only it did).
"""

from __future__ import annotations

import math
import struct
from collections.abc import MutableSequence, Sequence
from dataclasses import dataclass, field
from typing import Final

from canopen_dict import load_dictionary
from canopen_dict.indices import CurrentControlSub, MotorDataSub, ODIndex, PositionControlSub, VelocityControlSub
from canopen_dict.units import (
    TAU,
    a_to_ma,
    acceleration_feed_forward_to_a_s2_per_rad,
    current_i_gain_to_v_per_a_s,
    current_p_gain_to_v_per_a,
    hundred_ms_to_s,
    ma_to_a,
    position_d_gain_to_a_s_per_rad,
    position_i_gain_to_a_per_rad_s,
    position_p_gain_to_a_per_rad,
    rad_s_to_rpm,
    round_half_away,
    rpm_per_s_to_rad_s2,
    rpm_to_rad_s,
    velocity_feed_forward_to_a_s_per_rad,
    velocity_i_gain_to_a_per_rad,
    velocity_p_gain_to_a_s_per_rad,
)

from .cia301.emcy import EmcyProducer
from .cia301.guarding import NodeGuarding
from .cia301.heartbeat import HeartbeatConsumer, HeartbeatProducer
from .cia301.nmt import NmtCommand, NmtSlave, NmtState
from .cia301.pdo import PdoService
from .cia301.sdo_abort import SdoAbort, SdoAbortError
from .cia301.sdo_server import SdoServer
from .cia301.store_restore import StoreRestore
from .cia402.homing import HOMING_METHODS, HomingMode, HomingParameters
from .cia402.interpolated_position import InterpolatedPositionMode, IpmLimits, decode_record
from .cia402.modes import IMPLEMENTED_MODES, OperationMode
from .cia402.profile_position import PositionProfileParameters, ProfilePositionMode
from .cia402.profile_velocity import ProfileVelocityMode
from .cia402.state_machine import EXTRA_STATUS_BITS as _EXTRA_STATUS_BITS
from .cia402.state_machine import POWER_STATES as _POWER_STATES
from .cia402.state_machine import DeviceStateMachine
from .cia402.words import State402, StatusWord
from .control.current_limit import I2tLimiter
from .control.motion_profile import ProfileShape, Trajectory
from .control.pi_current import PiCurrentController
from .control.pi_velocity import PiVelocityController
from .control.pid_position import PidPositionController
from .errors import ConfigError
from .faults import Reaction, lookup
from .frames import NMT_COB_ID, NMT_ERROR_CONTROL_BASE, SDO_RX_BASE, CanFrame, is_restricted_can_id
from .io import NEGATIVE_LIMIT_BIT, POSITIVE_LIMIT_BIT, DigitalInputs, SwitchLayout
from .motor.dc_motor import DcMotor, MotorParameters
from .motor.encoder import CurrentAverager, IncrementalEncoder, VelocityMeter
from .motor.power_stage import PowerStage
from .objdict import ObjectStore
from .storage import MemoryStorage, ParameterStorage

# Enum members as module constants: on Python 3.11 reading a member through its class (State402.FAULT) costs
# about 0.5 us, too much for a path that runs at 10 kHz per drive.
_NMT_OPERATIONAL = NmtState.OPERATIONAL
_NMT_PRE_OPERATIONAL = NmtState.PRE_OPERATIONAL
_NMT_STOPPED = NmtState.STOPPED
_MODE_CURRENT = OperationMode.CURRENT
_MODE_HOMING = OperationMode.HOMING
_MODE_INTERPOLATED_POSITION = OperationMode.INTERPOLATED_POSITION
_MODE_MASTER_ENCODER = OperationMode.MASTER_ENCODER
_MODE_POSITION = OperationMode.POSITION
_MODE_PROFILE_POSITION = OperationMode.PROFILE_POSITION
_MODE_PROFILE_VELOCITY = OperationMode.PROFILE_VELOCITY
_MODE_STEP_DIRECTION = OperationMode.STEP_DIRECTION
_MODE_VELOCITY = OperationMode.VELOCITY
_ST_FAULT = State402.FAULT
_ST_FAULT_REACTION_ACTIVE_ENABLED = State402.FAULT_REACTION_ACTIVE_ENABLED
_ST_MEASURE_INIT = State402.MEASURE_INIT
_ST_OPERATION_ENABLED = State402.OPERATION_ENABLED
_ST_QUICK_STOP_ACTIVE = State402.QUICK_STOP_ACTIVE
_SW_FOLLOWING_ERROR = int(StatusWord.FOLLOWING_ERROR)
_SW_INTERNAL_LIMIT_ACTIVE = int(StatusWord.INTERNAL_LIMIT_ACTIVE)
_SW_POSITION_REFERENCED = int(StatusWord.POSITION_REFERENCED)
_SW_TARGET_REACHED = int(StatusWord.TARGET_REACHED)
_SW_REMOTE = int(StatusWord.REMOTE)
_SW_NOT_EXTRA = ~_EXTRA_STATUS_BITS
# The state patterns `_statusword` tells the states by (``State402`` values, one per state).
_PATTERN_OPERATION_ENABLED = State402.OPERATION_ENABLED.statusword_pattern
_PATTERN_QUICK_STOP_ACTIVE = State402.QUICK_STOP_ACTIVE.statusword_pattern
_MODE_BY_VALUE = {int(m): m for m in OperationMode}
# The same for the dictionary keys the tick re-reads (`EposDrive._refresh_tick_parameters`).
_OD_MODES_OF_OPERATION = int(ODIndex.MODES_OF_OPERATION)
_OD_COB_ID_SYNC = int(ODIndex.COB_ID_SYNC)
_OD_CURRENT_MODE_SETTING_VALUE = int(ODIndex.CURRENT_MODE_SETTING_VALUE)
_OD_MOTOR_DATA = int(ODIndex.MOTOR_DATA)
_SUB_OUTPUT_CURRENT_LIMIT = int(MotorDataSub.OUTPUT_CURRENT_LIMIT)
_SUB_CONTINUOUS_CURRENT_LIMIT = int(MotorDataSub.CONTINUOUS_CURRENT_LIMIT)
_SUB_THERMAL_TIME_CONSTANT = int(MotorDataSub.THERMAL_TIME_CONSTANT_WINDING)
_TICK_KEYS = (  # 0x2030 first: the one that changes with every current set value (read on its own)
    (_OD_CURRENT_MODE_SETTING_VALUE, 0),
    (_OD_MODES_OF_OPERATION, 0),
    (_OD_COB_ID_SYNC, 0),
    (_OD_MOTOR_DATA, _SUB_OUTPUT_CURRENT_LIMIT),
    (_OD_MOTOR_DATA, _SUB_CONTINUOUS_CURRENT_LIMIT),
    (_OD_MOTOR_DATA, _SUB_THERMAL_TIME_CONSTANT),
)

TICK_US = 100  # current-loop period (10 kHz), the drive's base tick
SLOW_TICK_US = 1000  # velocity / position loops and measurements (1 kHz)

#: The row of one drive's current loop for quiet ticks run elsewhere (:meth:`EposDrive.begin_quiet_ticks`),
#: field by field: constants for the ticks, then the state carried from tick to tick, then the outputs.
QUIET_LAYOUT: Final = (
    "demand_a", "peak_a", "continuous_a", "i2t_decay", "kp", "ki_t", "supply_v",
    "k_e", "el_decay", "el_gain", "el_mean_i", "el_mean_u", "k_t", "overcurrent_a", "average_coefficient",
    "current_a", "average_a", "integrator_v", "pi_saturated", "ps_saturated", "mean_square_a2", "i2t_active",
    "omega_rad_s", "angle_rad",
    "sample_a", "clamped_demand_a", "limit_a", "torque_nm", "current_mode", "powered",
)  # fmt: skip
QUIET_FIELDS: Final = len(QUIET_LAYOUT)
#: The row of a free-shaft drive's quiet ticks (:mod:`hil.free_quiet`): :data:`QUIET_LAYOUT` (whose winding-only
#: columns ``el_*`` and ``torque_nm`` the free motor step does not use), then the free shaft's constants: the
#: load torque, the 12 coefficients of ``DcMotor.step`` and the 4 of ``DcMotor.step_open_circuit`` in the order of
#: ``DcMotor.step_coefficients`` / ``open_circuit_coefficients``, and the end stops (``has_stops`` 0 or 1, the
#: lower and upper stop, -inf / +inf where there is none). The row's length tells the drive which layout it gets.
FREE_QUIET_LAYOUT: Final = QUIET_LAYOUT + (
    "load_torque_nm",
    "p_ii", "p_iw", "g_iv", "g_il", "p_wi", "p_ww", "g_wv", "g_wl", "p_ti", "p_tw", "g_tv", "g_tl",
    "oc_ww", "oc_wl", "oc_tw", "oc_tl",
    "has_stops", "stop_low_rad", "stop_high_rad",
)  # fmt: skip
FREE_QUIET_FIELDS: Final = len(FREE_QUIET_LAYOUT)
_Q_CURRENT, _Q_AVERAGE, _Q_INTEGRATOR, _Q_PI_SATURATED, _Q_PS_SATURATED, _Q_MEAN_SQUARE, _Q_I2T_ACTIVE = range(15, 22)
_Q_OMEGA, _Q_ANGLE, _Q_SAMPLE, _Q_DEMAND, _Q_LIMIT, _Q_TORQUE, _Q_CURRENT_MODE, _Q_POWERED = range(22, 30)
_Q_FREE_CONSTANTS = QUIET_FIELDS  # the first column of FREE_QUIET_LAYOUT's own
# A row that is a writable, contiguous buffer of native float64 (a numpy row, a memoryview of one) is filled and read
# block by block, with one struct call each: the constants (columns 1-14), the state (15-29), a free shaft's constants.
_Q_CONSTANTS_STRUCT: Final = struct.Struct(f"={_Q_CURRENT - 1}d")
_Q_STATE_STRUCT: Final = struct.Struct(f"={QUIET_FIELDS - _Q_CURRENT}d")
_Q_FREE_STRUCT: Final = struct.Struct(f"={FREE_QUIET_FIELDS - QUIET_FIELDS}d")
_Q_STATE_OFFSET: Final = _Q_CURRENT * 8
_Q_FREE_OFFSET: Final = _Q_FREE_CONSTANTS * 8


def _is_float64_buffer(row: object) -> bool:
    """Whether ``row`` is a writable, C-contiguous, one-dimensional buffer of native float64."""
    try:
        view = memoryview(row)  # type: ignore[arg-type]
    except TypeError:
        return False
    with view:
        return view.format == "d" and view.ndim == 1 and view.c_contiguous and not view.readonly


# The objects an event-driven TPDO may map for a tick to count as quiet: the statusword, which changes inside
# quiet ticks only with the I2t limit (the caller stops before that tick).
_QUIET_STABLE_OBJECTS: Final = frozenset({(int(ODIndex.STATUSWORD), 0)})
_SLOW_TICK_S = SLOW_TICK_US * 1e-6
_MA_PER_A: Final = a_to_ma(1.0)  # the factor a_to_ma multiplies by (1000, an int: the same product)
_LIMIT_BITS = NEGATIVE_LIMIT_BIT | POSITIVE_LIMIT_BIT
_INT32_MASK = 0xFFFFFFFF
_floor = math.floor  # a module global costs less than the module's attribute on the TPDO path
_UINT32_OFF = 0xFFFFFFFF  # 0x6065 / 0x6067: this value switches the check off
_FOLLOWING_ERROR = 0x8611
_OVER_CURRENT = 0x2310
_OVER_VOLTAGE = 0x3210
_UNDER_VOLTAGE = 0x3220
_NEGATIVE_LIMIT_ERROR = 0xFF06
_POSITIVE_LIMIT_ERROR = 0xFF07
_SOFTWARE_LIMIT_ERROR = 0xFF09
_IPM_ERROR = 0xFF0C
_INT32_MIN, _INT32_MAX = -(1 << 31), (1 << 31) - 1  # 0x607D:01 / :02 values that switch a limit off
_CURRENT_MODE = int(_MODE_CURRENT)
_POSITION_MODES = frozenset(
    {_MODE_POSITION, _MODE_PROFILE_POSITION, _MODE_HOMING, _MODE_INTERPOLATED_POSITION}
)
# Modes whose demand is checked against the software position limits 0x607D (homing is not: the
# position is not referenced while it runs).
_SOFT_LIMIT_MODES = frozenset({_MODE_POSITION, _MODE_PROFILE_POSITION, _MODE_INTERPOLATED_POSITION})
_VELOCITY_MODES = frozenset({_MODE_VELOCITY, _MODE_PROFILE_VELOCITY})
_RAMP_STATES = frozenset({_ST_QUICK_STOP_ACTIVE, _ST_FAULT_REACTION_ACTIVE_ENABLED})
_INT32_HALF = 1 << 31  # wrap_int32 (epos.motor.encoder), written out in _one_khz_current
_INT32_SPAN = 1 << 32
# The regulator parameter sets whose gains (not the feed-forward factors) must not be negative.
_GAIN_INDICES = (
    ODIndex.CURRENT_CONTROL_PARAMETER_SET,
    ODIndex.VELOCITY_CONTROL_PARAMETER_SET,
    ODIndex.POSITION_CONTROL_PARAMETER_SET,
)
# Which regulator produced the current demand last (for a bumpless change of regulator).
_CURRENT, _VELOCITY, _POSITION = "current", "velocity", "position"


def _int32(value: int) -> int:
    """Wrap to INT32 as the drive's 32-bit position counter does."""
    value &= _INT32_MASK
    return value - (1 << 32) if value & 0x80000000 else value


@dataclass(frozen=True)
class DriveConfig:
    """What an EPOS2 does not keep in its object dictionary: the hardware around it.

    Attributes
    ----------
    motor : MotorParameters
        Winding and rotor of the motor (default: maxon RE 40 148867 with its 43:1 gear's
        15 g cm^2, as in seed 003).
    supply_voltage_v : float
        Power-stage supply; the PI output saturates at +-this value.
    load_torque_nm : float
        Constant torque on the free motor shaft, opposing positive motion (not used once the shaft
        belongs to an external model, :meth:`EposDrive.attach_shaft`).
    sdo_timeout_us : int
        Server-side time-out of a segmented SDO transfer.
    switches : SwitchLayout or None
        Home and limit switches on the digital inputs (0x2071:01) and the free shaft's end stops;
        None (default): no switch is wired.
    undervoltage_v, overvoltage_v : float
        Supply window: below / above it the drive raises EMCY 0x3220 / 0x3210 and stays in Fault
        until the supply is back inside (:meth:`EposDrive.set_supply_voltage`).
        EPOS2-UNCONFIRMED: the trip levels are not published; 10 V and 75 V bracket the 70/10's
        11..70 V supply range.
    overcurrent_a : float
        Hardware over-current trip (EMCY 0x2310) on the measured winding current.
        EPOS2-UNCONFIRMED: the trip level is not published; 50 A is twice the 70/10's 25 A peak output.
    """

    motor: MotorParameters = field(default_factory=MotorParameters.maxon_148867)
    supply_voltage_v: float = 24.0
    load_torque_nm: float = 0.0
    sdo_timeout_us: int = 500_000
    switches: SwitchLayout | None = None
    undervoltage_v: float = 10.0
    overvoltage_v: float = 75.0
    overcurrent_a: float = 50.0

    def __post_init__(self) -> None:
        if not self.supply_voltage_v > 0:
            raise ConfigError(f"supply_voltage_v must be positive, got {self.supply_voltage_v}")
        if not 0.0 <= self.undervoltage_v < self.overvoltage_v or not math.isfinite(self.overvoltage_v):
            raise ConfigError(
                f"undervoltage_v / overvoltage_v must satisfy 0 <= under < over < inf, got "
                f"{self.undervoltage_v} / {self.overvoltage_v}"
            )
        if not (self.overcurrent_a > 0 and math.isfinite(self.overcurrent_a)):
            raise ConfigError(f"overcurrent_a must be positive and finite, got {self.overcurrent_a}")
        if self.switches is not None and not isinstance(self.switches, SwitchLayout):
            raise ConfigError(f"switches must be a SwitchLayout or None, got {self.switches!r}")
        if self.sdo_timeout_us <= 0 or self.sdo_timeout_us % TICK_US:
            raise ConfigError(f"sdo_timeout_us must be a positive multiple of {TICK_US} us, got {self.sdo_timeout_us}")


class EposDrive:
    """One emulated EPOS2 70/10 on the CAN bus.

    Parameters
    ----------
    node_id : int
        CANopen node ID, 1..127.
    config : DriveConfig, optional
        Motor, supply and load; defaults to seed 003's motor on 24 V with a free shaft.
    storage : ParameterStorage, optional
        Non-volatile memory for 'save' (0x1010); in memory if not given.
    """

    def __init__(self, node_id: int, config: DriveConfig | None = None, *, storage: ParameterStorage | None = None) -> None:
        if not 1 <= node_id <= 127:
            raise ConfigError(f"node ID must be 1..127, got {node_id}")
        self.node_id = node_id
        self.config = config or DriveConfig()
        self.store = ObjectStore(load_dictionary(node_id))
        self.store.watch(_TICK_KEYS[1:])  # `_refresh_tick_parameters`
        self.storage: ParameterStorage = storage if storage is not None else MemoryStorage()

        # Physics: motor with its free shaft, power stage, encoder, measurements.
        self.motor = DcMotor(self.config.motor, TICK_US)
        self.power_stage = PowerStage(self.config.supply_voltage_v)
        self.current_controller = PiCurrentController(0.0, 0.0, TICK_US)
        self.encoder = IncrementalEncoder()
        self.velocity_meter = VelocityMeter(self.encoder.counts_per_turn, SLOW_TICK_US)
        self.current_averager = CurrentAverager()
        self.i2t = I2tLimiter(TICK_US)
        self._position_offset_qc = 0
        self._rad_per_qc = TAU / self.encoder.counts_per_turn
        self.current_demand_a = 0.0
        # The 1 kHz cascade above the current loop, and the modes that feed it.
        self.velocity_controller = PiVelocityController(0.0, 0.0, SLOW_TICK_US)
        self.position_controller = PidPositionController(0.0, 0.0, 0.0, SLOW_TICK_US)
        self.profile_position = ProfilePositionMode(_SLOW_TICK_S)
        self.profile_velocity = ProfileVelocityMode(_SLOW_TICK_S)
        self.homing = HomingMode(_SLOW_TICK_S)
        self.interpolated_position = InterpolatedPositionMode()
        self.position_referenced = False  # statusword bit 15: set when homing is attained
        self.regulator_demand_a = 0.0  # current demand from the 1 kHz regulators, held between samples
        self.position_demand_rad = 0.0
        self.velocity_demand_rad_s = 0.0
        self.acceleration_demand_rad_s2 = 0.0
        self.position_actual_rad = 0.0  # the encoder position the 1 kHz loops sampled last
        self.following_error_rad = 0.0
        self._running_mode: OperationMode | None = None
        self._regulator: str | None = None
        self._following_error_latched = False
        self._slow_sample = 0
        self._quick_stop_ramp: Trajectory | None = None
        self._quick_stop_start = 0
        self._quick_stop_ramp_done = False
        self._current_limit_a = 0.0
        self.current_sample_a = 0.0  # the current the loop measured in the last tick
        self.load_torque_nm = self.config.load_torque_nm
        # The mechanical port: free shaft (False) or one owned by an external model (attach_shaft).
        self._external_shaft = False
        self._shaft_torque_nm = 0.0  # external shaft: mean k_t i over the last tick
        # begin_quiet_ticks: the row its constants were last written to and what they came from (_quiet_key), and
        # that row again if it is a float64 buffer (filled and read with struct calls), else None.
        self._quiet_key: tuple[object, ...] | None = None
        self._quiet_buffer: object = None
        # A stretch granted past a whole millisecond (begin_quiet_ticks' through_ms): that millisecond, until its 1 kHz
        # tasks run (quiet_whole_ms); and the last whole millisecond whose tasks ran so, which the tick must not repeat.
        self._quiet_pass_us: int | None = None
        # Whether that millisecond's tasks are current mode's, powered and running (_passes_whole_ms): quiet_whole_ms
        # then does only what they change (the velocity meter, the 1 kHz outputs).
        self._quiet_pass_current = False
        self._slow_done_us: int | None = None
        self._port_tick_us: int | None = None  # a tick paused at the mechanical port (advance_to_port)
        # Digital inputs and the free shaft's end stops (DriveConfig.switches).
        layout = self.config.switches
        self._inputs = DigitalInputs(layout) if layout is not None else None
        self._stops_rad = layout.stops_rad() if layout is not None and layout.has_stops else None
        self._previous_count: int | None = None  # raw encoder count at the last sample (index pulses)
        # Protections (checked at 1 kHz, the over-current at 10 kHz); each latch holds while its cause lasts.
        self._supply_error: int | None = None
        self._overcurrent_a = self.config.overcurrent_a
        self._overcurrent_latched = False
        self._limit_switch_latched = 0
        self._soft_limit_latched = False

        # Protocol services.
        self.nmt = NmtSlave(node_id)
        self.sdo = SdoServer(self.store, node_id, timeout_us=self.config.sdo_timeout_us)
        self.pdo = PdoService(self.store, self.report_error, nmt_state=lambda: self.nmt.state)
        self.emcy = EmcyProducer(self.store)
        self.heartbeat = HeartbeatProducer(self.store, node_id)
        self.heartbeat_consumer = HeartbeatConsumer(self.store, lambda _node: self.report_error(0x8130))
        self.guarding = NodeGuarding(self.store, node_id, lambda: self.report_error(0x8130))
        self.state_machine = DeviceStateMachine()
        self.store_restore = StoreRestore(self.store, self.storage, lambda: not self.state_machine.power_enabled)

        self._inbound: list[CanFrame] = []
        if type(self).receive is EposDrive.receive:
            # What receive does, without its call: a scheduler delivers every frame to every drive.
            self.receive = self._inbound.append  # type: ignore[method-assign]
        # Frames made by the frames begin_quiet_ticks took in, for a tick that then ran the ordinary way.
        self._dispatched: list[CanFrame] = []
        self._next_tick_us = 0
        self._error_control_id = NMT_ERROR_CONTROL_BASE + node_id
        self._sdo_rx_id = SDO_RX_BASE + node_id
        # The fixed identifiers `_dispatch` looks at first: NMT, every node's error control, our SDO requests.
        self._control_ids = frozenset(
            {NMT_COB_ID, self._sdo_rx_id, *range(NMT_ERROR_CONTROL_BASE + 1, NMT_ERROR_CONTROL_BASE + 128)}
        )
        # `_wanted_ids`: the store revision and PDO identifiers it was found for, and the SYNC identifier with the set.
        self._wanted: tuple[int, frozenset[int], tuple[int, frozenset[int]]] = (-1, frozenset(), (-1, frozenset()))
        # Stored values the 10 kHz tick uses, cached per store revision (`_refresh_tick_parameters`).
        self._tick_revision = -1
        self._read_current_set_value = self.store.stored_getter(*_TICK_KEYS[0])
        self._read_tick_values = self.store.stored_reader(_TICK_KEYS[1:])
        # The others change seldom: the store counts their changes apart (``watched_revision``, watched from the
        # store's making, before any writer of theirs), and they are re-read only when that has moved.
        self._tick_watched_revision = -1
        # What they were derived from last (0x2030, then the others).
        self._tick_current_raw: int | bytes | None = None
        self._tick_raw: tuple[int | bytes, ...] | None = None
        self._mode_value = 0
        self._sync_can_id = 0
        self._current_set_value_a = 0.0
        self._peak_current_a = 0.0
        self._continuous_current_a = 0.0
        self._thermal_time_constant_s = 0.0
        self._torque_constant_nm_a = self.config.motor.torque_constant_nm_a
        self._booted = False
        self._pending_reset: NmtCommand | None = None
        self.frames_ignored = 0
        self._install_objects()

    # -- object dictionary glue -------------------------------------------------------------

    def _install_objects(self) -> None:
        store = self.store
        store.add_reader(ODIndex.STATUSWORD, 0, self._statusword)
        store.add_reader(ODIndex.MODES_OF_OPERATION_DISPLAY, 0, lambda: int(store.stored(ODIndex.MODES_OF_OPERATION)))
        store.add_reader(ODIndex.POSITION_ACTUAL_VALUE, 0, self.position_actual_qc)
        store.add_reader(ODIndex.VELOCITY_ACTUAL_VALUE, 0, lambda: self.velocity_meter.rpm)
        store.add_reader(ODIndex.VELOCITY_SENSOR_ACTUAL_VALUE, 0, lambda: self.velocity_meter.qc_per_s)
        store.add_reader(ODIndex.CURRENT_ACTUAL_VALUE, 0, self._current_actual_ma)
        store.add_reader(ODIndex.CURRENT_ACTUAL_VALUE_AVERAGED, 0, lambda: self._to_int16_ma(self.current_averager.current_a))
        store.add_reader(ODIndex.CURRENT_DEMAND_VALUE, 0, lambda: self._to_int16_ma(self.current_demand_a))
        store.add_reader(ODIndex.INCREMENTAL_ENCODER_1_COUNTER, 0, lambda: self.position_actual_qc() & _INT32_MASK)
        store.add_reader(ODIndex.POSITION_DEMAND_VALUE, 0, self._position_demand_qc)
        store.add_reader(ODIndex.VELOCITY_DEMAND_VALUE, 0, self._velocity_demand_rpm)
        store.add_reader(ODIndex.FOLLOWING_ERROR_ACTUAL_VALUE, 0, self._following_error_qc)
        store.add_listener(ODIndex.CONTROLWORD, self._on_controlword)
        store.add_validator(ODIndex.MODES_OF_OPERATION, self._validate_mode)
        store.add_validator(ODIndex.MOTION_PROFILE_TYPE, self._validate_profile_type)
        for index in _GAIN_INDICES:
            store.add_validator(index, self._validate_gain)
        store.add_validator(ODIndex.COB_ID_SYNC, self._validate_sync_cob_id)
        store.add_listener(ODIndex.CURRENT_CONTROL_PARAMETER_SET, lambda _sub, _v: self._apply_current_gains())
        store.add_listener(ODIndex.VELOCITY_CONTROL_PARAMETER_SET, lambda _sub, _v: self._apply_velocity_gains())
        store.add_listener(ODIndex.POSITION_CONTROL_PARAMETER_SET, lambda _sub, _v: self._apply_position_gains())
        store.add_validator(ODIndex.SENSOR_CONFIGURATION, self._validate_disabled)
        store.add_listener(ODIndex.SENSOR_CONFIGURATION, lambda _sub, _v: self._apply_encoder())
        # Digital inputs, homing, the interpolation buffer.
        store.add_reader(ODIndex.DIGITAL_INPUT_FUNCTIONALITIES, 1, self._digital_input_state)
        store.add_validator(ODIndex.HOMING_METHOD, self._validate_homing_method)
        ipm = self.interpolated_position
        store.add_listener(ODIndex.INTERPOLATION_DATA_RECORD, lambda _sub, value: self._ipm_record(int(value)))
        store.add_listener(ODIndex.INTERPOLATION_DATA_CONFIGURATION, self._ipm_configuration_written)
        store.add_reader(ODIndex.INTERPOLATION_DATA_CONFIGURATION, 2, lambda: ipm.free)
        store.add_reader(ODIndex.INTERPOLATION_DATA_CONFIGURATION, 4, lambda: ipm.used)
        store.add_reader(ODIndex.INTERPOLATION_BUFFER, 1, self._ipm_buffer_status)

    @staticmethod
    def _to_int16_ma(current_a: float) -> int:
        """``current_a`` in mA as ``a_to_ma`` rounds it (half away from zero), saturated to INT16.

        A TxPDO samples 0x6078 at every SYNC: ``a_to_ma``'s arithmetic is repeated here for the values that
        saturate nowhere near (two calls fewer); the rest (large, infinite, NaN) go through it, which raises
        what it raises.
        """
        ma = current_a * _MA_PER_A
        if -40000.0 < ma < 40000.0:
            magnitude = abs(ma)
            whole = math.floor(magnitude)
            if magnitude - whole >= 0.5:  # exact, as in round_half_away
                whole += 1
            ma = -whole if ma < 0 else whole
        else:
            ma = a_to_ma(current_a)
        return -32768 if ma < -32768 else 32767 if ma > 32767 else ma  # max/min cost ten times as much

    def _current_actual_ma(self) -> int:
        """0x6078: ``_to_int16_ma(current_sample_a)``, its arithmetic repeated here (a TxPDO samples it at every SYNC:
        one call instead of two); large, infinite and NaN values go through it."""
        current_a = self.current_sample_a
        ma = current_a * _MA_PER_A
        if -32768.0 < ma < 32768.0:  # rounds to -32768..32768 (half away from zero): in range but 32768
            magnitude = abs(ma)
            whole = math.floor(magnitude)
            if magnitude - whole >= 0.5:  # exact, as in round_half_away
                whole += 1
            if ma < 0:
                return -whole
            return 32767 if whole > 32767 else whole
        return self._to_int16_ma(current_a)

    def _validate_mode(self, _sub: int, value: int | bytes) -> None:
        try:
            mode = OperationMode(int(value))
        except ValueError:
            raise SdoAbortError(SdoAbort.VALUE_RANGE, f"no operation mode {value}") from None
        if mode in (_MODE_MASTER_ENCODER, _MODE_STEP_DIRECTION):
            # EPOS2-DEVIATION: the EPOS2 runs master encoder (-5) and step/direction (-6) from pulses on
            # its digital inputs, which the emulator does not wire. The value is a valid EPOS2 mode, so
            # "value range exceeded" (0x06090030) would be wrong; the drive's answer to a mode its
            # configuration cannot serve is "general parameter incompatibility" (0x06040043, reference 5.5).
            raise SdoAbortError(
                SdoAbort.PARAMETER_INCOMPATIBLE, f"operation mode {mode.name}: no digital position input wired"
            )
        if mode not in IMPLEMENTED_MODES:
            # EPOS2-DEVIATION: diagnostic mode (-4) is maxon's GUI-only mode (listed by the gen-1
            # specification alone); it is refused as out of range.
            raise SdoAbortError(SdoAbort.VALUE_RANGE, f"operation mode {mode.name} not emulated")

    @staticmethod
    def _validate_gain(sub: int, value: int | bytes) -> None:
        # [G1]: the regulator gains (INT16) range over 0..32767; a negative one is refused before it reaches a
        # regulator. The feed-forward factors (UINT16) cannot be negative.
        if isinstance(value, int) and value < 0:
            raise SdoAbortError(SdoAbort.VALUE_RANGE, f"regulator gain (sub {sub}) {value}: 0..32767 only")

    @staticmethod
    def _validate_sync_cob_id(_sub: int, value: int | bytes) -> None:
        # EPOS2-UNCONFIRMED: a COB-ID SYNC on a CAN-ID CiA 301 reserves (epos.frames.RESTRICTED_CAN_IDS) is
        # refused with 0x06090030, as the PDO and EMCY COB-IDs are; bit 31 does not exempt it (a SYNC consumer
        # has no "invalid" bit).
        can_id = int(value) & 0x7FF
        if is_restricted_can_id(can_id):
            raise SdoAbortError(SdoAbort.VALUE_RANGE, f"CAN-ID 0x{can_id:03X} is restricted")

    @staticmethod
    def _validate_homing_method(_sub: int, value: int | bytes) -> None:
        # EPOS2-UNCONFIRMED: 0x6098 takes the methods of the reference's table (2.5) only; others (the
        # CiA 402 methods 3..6, 8..10, 12..16, 19..22, 24..26, 28..32, 36, 37) are refused with 0x06090030.
        if int(value) not in HOMING_METHODS:
            raise SdoAbortError(SdoAbort.VALUE_RANGE, f"homing method {value} not supported by the EPOS2")

    def _digital_input_state(self) -> int:
        """0x2071:01: the switch functionalities, polarity 0x2071:03 applied, masked with 0x2071:02.

        EPOS2-UNCONFIRMED: the mask selects the functionalities shown (and acted on); a polarity bit of 1
        inverts the input; the execution mask 0x2071:04 is not used (limit switches always act).
        """
        if self._inputs is None:
            physical = 0
        else:
            physical = self._inputs.bits(self.motor.angle_rad)
        store = self.store
        index = ODIndex.DIGITAL_INPUT_FUNCTIONALITIES
        mask = int(store.stored(index, 2))
        polarity = int(store.stored(index, 3))
        return (physical ^ (polarity & 0x0007)) & mask

    def _ipm_record(self, value: int) -> None:
        position_qc, velocity_rpm, time_ms = decode_record(value)
        if self.interpolated_position.push(position_qc * self._rad_per_qc, rpm_to_rad_s(velocity_rpm), time_ms):
            self.report_error(_IPM_ERROR)  # overflow

    def _ipm_configuration_written(self, sub: int, value: int | bytes) -> None:
        if sub == 6:
            self.interpolated_position.buffer_clear(int(value))

    def _ipm_buffer_status(self) -> int:
        store = self.store
        return self.interpolated_position.buffer_status(
            int(store.stored(ODIndex.INTERPOLATION_BUFFER, 2)), int(store.stored(ODIndex.INTERPOLATION_BUFFER, 3))
        )

    @staticmethod
    def _validate_profile_type(_sub: int, value: int | bytes) -> None:
        # EPOS2-UNCONFIRMED: 0x6086 takes 0 (trapezoidal) and 1 (sin^2) only; other values are refused
        # with 0x06090030 (the gen-1 specification lists no others).
        try:
            ProfileShape(int(value))
        except ValueError:
            raise SdoAbortError(SdoAbort.VALUE_RANGE, f"motion profile type {value}: 0 or 1 only") from None

    def _validate_disabled(self, _sub: int, _value: int | bytes) -> None:
        if self.state_machine.power_enabled:
            raise SdoAbortError(SdoAbort.DEVICE_STATE, "only while the power stage is disabled")

    def _apply_current_gains(self) -> None:
        p_raw = int(self.store.stored(ODIndex.CURRENT_CONTROL_PARAMETER_SET, CurrentControlSub.P_GAIN))
        i_raw = int(self.store.stored(ODIndex.CURRENT_CONTROL_PARAMETER_SET, CurrentControlSub.I_GAIN))
        self.current_controller.set_gains(current_p_gain_to_v_per_a(p_raw), current_i_gain_to_v_per_a_s(i_raw))

    def _apply_velocity_gains(self) -> None:
        store, cpt = self.store, self.encoder.counts_per_turn
        index = ODIndex.VELOCITY_CONTROL_PARAMETER_SET
        self.velocity_controller.set_gains(
            velocity_p_gain_to_a_s_per_rad(int(store.stored(index, VelocityControlSub.P_GAIN)), cpt),
            velocity_i_gain_to_a_per_rad(int(store.stored(index, VelocityControlSub.I_GAIN)), cpt),
        )
        self.velocity_controller.set_feed_forward(
            velocity_feed_forward_to_a_s_per_rad(int(store.stored(index, VelocityControlSub.VELOCITY_FEEDFORWARD))),
            acceleration_feed_forward_to_a_s2_per_rad(
                int(store.stored(index, VelocityControlSub.ACCELERATION_FEEDFORWARD))
            ),
        )

    def _apply_position_gains(self) -> None:
        store, cpt = self.store, self.encoder.counts_per_turn
        index = ODIndex.POSITION_CONTROL_PARAMETER_SET
        self.position_controller.set_gains(
            position_p_gain_to_a_per_rad(int(store.stored(index, PositionControlSub.P_GAIN)), cpt),
            position_i_gain_to_a_per_rad_s(int(store.stored(index, PositionControlSub.I_GAIN)), cpt),
            position_d_gain_to_a_s_per_rad(int(store.stored(index, PositionControlSub.D_GAIN)), cpt),
        )
        self.position_controller.set_feed_forward(
            velocity_feed_forward_to_a_s_per_rad(int(store.stored(index, PositionControlSub.VELOCITY_FEEDFORWARD))),
            acceleration_feed_forward_to_a_s2_per_rad(
                int(store.stored(index, PositionControlSub.ACCELERATION_FEEDFORWARD))
            ),
        )

    def _apply_encoder(self) -> None:
        lines = int(self.store.stored(ODIndex.SENSOR_CONFIGURATION, 1))
        inverted = bool(int(self.store.stored(ODIndex.SENSOR_CONFIGURATION, 4)) & 1)
        old = self.position_actual_qc() if self._booted else 0
        self.encoder = IncrementalEncoder(lines, inverted=inverted)
        self.velocity_meter = VelocityMeter(self.encoder.counts_per_turn, SLOW_TICK_US)
        self._rad_per_qc = TAU / self.encoder.counts_per_turn
        # The regulator gains are per quadcount (canopen_dict.units): a new resolution changes them in SI.
        self._apply_velocity_gains()
        self._apply_position_gains()
        # A new resolution rescales the counter; keep the reported position continuous (but no longer
        # referenced to a home position).
        self.position_referenced = False
        # A new resolution rescales the counter; keep the reported position continuous.
        self._position_offset_qc = self.encoder.count(self.motor.angle_rad) - old
        self.velocity_meter.update(self.encoder.count(self.motor.angle_rad))

    def _mode(self) -> int:
        return int(self.store.stored(_OD_MODES_OF_OPERATION))

    def _statusword(self) -> int:
        """0x6041: the state machine's bits, bit 9 in NMT Operational, and the drive's and the running mode's bits.

        What ``state_machine.statusword(remote=..., extra=...)`` returns, composed here from the state's pattern (one
        per state, so it tells the state too) without that call's keyword arguments: a TxPDO samples it at every
        SYNC. Bits outside ``EXTRA_STATUS_BITS`` (none of those below) go through it, which raises what it raises.
        """
        sm = self.state_machine
        pattern = sm.status_pattern
        extra = _SW_INTERNAL_LIMIT_ACTIVE if self.i2t.active else 0
        if self._following_error_latched:
            extra |= _SW_FOLLOWING_ERROR
        if pattern == _PATTERN_OPERATION_ENABLED:  # sm.operation_enabled
            running = self._running_mode
            if running is _MODE_PROFILE_POSITION:
                extra |= self.profile_position.status_bits
            elif running is _MODE_PROFILE_VELOCITY:
                extra |= self.profile_velocity.status_bits
            elif running is _MODE_HOMING:
                extra |= self.homing.status_bits
            elif running is _MODE_INTERPOLATED_POSITION:
                extra |= self.interpolated_position.status_bits
        elif pattern == _PATTERN_QUICK_STOP_ACTIVE and self._quick_stop_ramp_done:  # sm.quick_stop_active
            # EPOS2-UNCONFIRMED: target reached (bit 10) shown once the quick-stop ramp has ended, as
            # CiA 402 does for quick-stop option codes that stay in Quick Stop Active.
            extra |= _SW_TARGET_REACHED
        if self.position_referenced:
            extra |= _SW_POSITION_REFERENCED
        if extra & _SW_NOT_EXTRA:
            return sm.statusword(remote=self.nmt.state is _NMT_OPERATIONAL, extra=extra)
        if self.nmt.state is _NMT_OPERATIONAL:
            return pattern | extra | _SW_REMOTE
        return pattern | extra

    def _position_demand_qc(self) -> int:
        """0x6062: the demand of the position regulator (the actual position outside the position modes)."""
        return _int32(round_half_away(self.position_demand_rad / self._rad_per_qc))

    def _velocity_demand_rpm(self) -> int:
        """0x606B: the velocity demand of the profile, the set value or the quick-stop ramp."""
        return max(-(1 << 31), min((1 << 31) - 1, rad_s_to_rpm(self.velocity_demand_rad_s)))

    def _following_error_qc(self) -> int:
        """0x20F4 (INT16): position demand - position actual, in qc, saturated (0 outside the position modes)."""
        return max(-32768, min(32767, round_half_away(self.following_error_rad / self._rad_per_qc)))

    def _on_controlword(self, _sub: int, value: int | bytes) -> None:
        """0x6040 written: the state machine latches it, then the modes see it (one listener, in this order)."""
        sm = self.state_machine
        if type(value) is int and value == sm._controlword:
            # sm.write_controlword(value) on the value written last (a cyclic host's every write), its repeated-value
            # branch written out: no edge of bit 7, still a command to act on.
            controlword = value
            sm._command_pending = True
        else:
            controlword = value if type(value) is int else int(value)  # an RxPDO's field is an int already
            sm.write_controlword(controlword)
        # The modes latch the edges of bit 4 between writes (profile position takes bits 5 and 6 with its edge): a
        # write that leaves bit 4 as each of them saw it last changes nothing in them (a cyclic host's every write).
        bit4 = (controlword & 0x0010) != 0
        if (
            self.profile_position.controlword_bit4 is not bit4
            or self.homing.controlword_bit4 is not bit4
            or self.interpolated_position.controlword_bit4 is not bit4
        ):
            self._controlword_written(controlword, sm)

    def _controlword_written(self, value: int, sm: DeviceStateMachine) -> None:
        accept = sm.operation_enabled and int(self.store.stored(_OD_MODES_OF_OPERATION)) == _MODE_PROFILE_POSITION
        self.profile_position.controlword_written(value, accept=accept)
        self.homing.controlword_written(value)
        self.interpolated_position.controlword_written(value)

    def position_actual_qc(self) -> int:
        """0x6064: encoder count since the last reset, wrapped to INT32."""
        # encoder.count and _int32, inline: a TPDO samples it at every SYNC.
        encoder = self.encoder
        count = _floor(self.motor.angle_rad * encoder.counts_per_rad)
        value = ((-count if encoder.inverted else count) - self._position_offset_qc) & _INT32_MASK
        return value - (1 << 32) if value & 0x80000000 else value

    # -- the supply ---------------------------------------------------------------------------

    @property
    def supply_voltage_v(self) -> float:
        """The power stage's supply voltage now, V."""
        return self.power_stage.supply_voltage_v

    def set_supply_voltage(self, voltage_v: float) -> None:
        """Change the power supply at run time (a scenario's sagging, failing or overshooting supply).

        The current loop saturates at the new voltage from the next tick. At the next 1 kHz sample a
        voltage outside ``[config.undervoltage_v, config.overvoltage_v]`` raises EMCY 0x3220 (under) or
        0x3210 (over) with the "disable" reaction; the fault cannot be reset while the voltage stays outside
        (reference 4.5, transition 15: "clear fault if no fault is still present").

        Parameters
        ----------
        voltage_v : float
            Supply voltage, V, finite and >= 0 (0: supply off).

        Raises
        ------
        ValueError
            If ``voltage_v`` is not a finite number >= 0.
        """
        self.power_stage.set_supply_voltage(voltage_v)

    @property
    def fault_persists(self) -> bool:
        """Whether the cause of a fault is still present, so that a fault reset is refused now.

        True while the supply is outside its window (EMCY 0x3210 / 0x3220). The other errors describe
        an event (over-current, lost master, following error, a limit passed) whose cause ends with
        the fault reaction; their faults may be reset at once.
        """
        return self._supply_error is not None

    # -- the mechanical port ------------------------------------------------------------------

    @property
    def motor_parameters(self) -> MotorParameters:
        """The motor's data (``config.motor``): an external mechanical model takes the rotor inertia from it."""
        return self.config.motor

    @property
    def external_shaft(self) -> bool:
        """Whether the shaft belongs to an external mechanical model (:meth:`attach_shaft`)."""
        return self._external_shaft

    @property
    def motor_torque_nm(self) -> float:
        """Electromagnetic torque the motor produced over the last tick, N m.

        External shaft: the mean of ``k_t i`` over the tick, exact for the held voltage and shaft speed,
        so that holding it over the tick gives the mechanics the impulse the winding delivered (0 while the
        power stage is off). Free shaft: ``k_t i`` at the end of the tick.
        """
        if self._external_shaft:
            return self._shaft_torque_nm
        return self.motor.torque_nm

    def attach_shaft(self, angle_rad: float = 0.0, omega_rad_s: float = 0.0) -> None:
        """Hand the motor shaft to an external mechanical model, with its initial angle and speed.

        From then on each tick integrates only the winding (:meth:`~epos.motor.DcMotor.step_electrical`,
        shaft speed held over the tick), exposes the torque in :attr:`motor_torque_nm`, and takes the
        shaft's angle and speed from :meth:`set_shaft_state`. The rotor inertia and viscous friction of
        :attr:`motor_parameters` are the external model's to account for; ``load_torque_nm`` is not used.
        The encoder counts from the angle given here: 0x6064 reads 0 at boot, as an incremental encoder
        does at power-on.

        Parameters
        ----------
        angle_rad, omega_rad_s : float
            Shaft angle (rad) and speed (rad/s) at the first tick.

        Raises
        ------
        ConfigError
            If the drive has run a tick already (the shaft changes owner only before power-on).
        ValueError
            If a value is not finite.
        """
        if self._booted or self._next_tick_us != 0:
            raise ConfigError(f"node {self.node_id}: attach_shaft must be called before the drive's first tick")
        self._external_shaft = True
        self.set_shaft_state(angle_rad, omega_rad_s)

    def set_shaft_state(self, angle_rad: float, omega_rad_s: float) -> None:
        """The external model's shaft angle (rad, unwrapped) at the end of the tick just run, and its speed (rad/s).

        The encoder, the velocity measurement and the position objects see this angle. The next tick's
        winding step holds this speed for its back-EMF: the speed at the end of the tick, or better the mean
        speed the model predicts over the next tick (what :class:`hil.cosim.CoSimulation` passes).

        Raises
        ------
        RuntimeError
            If the shaft is the drive's own (call :meth:`attach_shaft` first).
        ValueError
            If a value is not finite.
        """
        if not self._external_shaft:
            raise RuntimeError(f"node {self.node_id}: the shaft is the drive's own; call attach_shaft() first")
        if not (math.isfinite(angle_rad) and math.isfinite(omega_rad_s)):
            raise ValueError(f"node {self.node_id}: shaft state must be finite, got ({angle_rad!r}, {omega_rad_s!r})")
        motor = self.motor
        motor.angle_rad = float(angle_rad)
        motor.omega_rad_s = float(omega_rad_s)

    def advance_to_port(self, now_us: int) -> list[CanFrame]:
        """Run the ticks up to ``now_us``, the last one only up to its mechanical port (steps 1-6).

        A tick paused at the port is completed by :meth:`finish_tick`, normally after the external model
        has moved the shaft over the tick and called :meth:`set_shaft_state`; :meth:`advance` and
        :meth:`advance_to_port` complete it first if it is still paused. ``advance_to_port(t)`` followed
        by ``finish_tick()`` does what ``advance(t)`` does.

        Returns
        -------
        list of CanFrame
            The frames produced so far, in order.
        """
        out: list[CanFrame] = []
        if self._port_tick_us is not None:
            self._finish_paused_tick(out)
        while self._next_tick_us <= now_us:
            tick_us = self._next_tick_us
            self._tick_to_port(tick_us, out)
            self._next_tick_us = tick_us + TICK_US
            if self._next_tick_us > now_us:
                self._port_tick_us = tick_us
                break
            self._tick_from_port(tick_us, out)
        return out

    def finish_tick(self) -> list[CanFrame]:
        """Complete the tick paused at the mechanical port (steps 7-8) and return its frames ([] if none)."""
        out: list[CanFrame] = []
        tick_us = self._port_tick_us
        if tick_us is not None:  # `_finish_paused_tick`, one call less on the co-simulation's path
            self._port_tick_us = None
            self._tick_from_port(tick_us, out)
        return out

    def _finish_paused_tick(self, out: list[CanFrame]) -> None:
        tick_us = self._port_tick_us
        assert tick_us is not None
        self._port_tick_us = None
        self._tick_from_port(tick_us, out)

    # -- quiet ticks, run elsewhere -------------------------------------------------------------

    def begin_quiet_ticks(
        self,
        now_us: int,
        max_ticks: int,
        row: MutableSequence[float],
        past_made: bool = False,
        through_ms: bool = False,
    ) -> int:
        """How many ticks from ``now_us`` on are quiet for this drive, and its current loop's data in ``row``.

        A quiet tick is one in which what arrives leaves nothing to do but send what it made at once (a
        synchronous RxPDO is latched, another node's PDO ignored, a SYNC's TxPDOs sampled), the state machine and
        the protocol services have nothing due, and no 1 kHz task runs before its end (a stretch may end at a
        whole millisecond, whose 1 kHz tasks follow its current loop: :meth:`end_quiet_ticks` runs them): only
        the 10 kHz current loop works, on a demand that stays constant (or, with the power stage off, the winding
        stays open). Such ticks are run elsewhere for
        several drives at once: for external-shaft drives by :class:`hil.cosim.CoSimulation` with the plant, for
        free-shaft drives by :class:`hil.free_quiet.FreeQuietGroup` (the motor's own :meth:`DcMotor.step
        <epos.motor.DcMotor.step>` and end stops), each in one compiled call whose arithmetic repeats
        :meth:`_drive_step`'s bit for bit. The caller may run fewer ticks than returned (it stops before a
        tick that would trip the over-current protection or switch the I2t limit, whose statusword bit
        an event-driven TPDO may carry) and hands the row back to :meth:`end_quiet_ticks`.

        Parameters
        ----------
        now_us : int
            The next tick's time (``next_deadline_us()``).
        max_ticks : int
            The most ticks the caller will run.
        row : mutable sequence of float
            Its length selects the layout: :data:`QUIET_FIELDS` (:data:`QUIET_LAYOUT`) for an external shaft,
            :data:`FREE_QUIET_FIELDS` (:data:`FREE_QUIET_LAYOUT`) for the drive's own free shaft; a drive whose
            shaft is of the other kind returns 0. Filled with that layout when the result is positive: the
            constant columns only when the row is another object than last time or something they come from
            changed (so a caller keeps each drive's row, and nothing else writes its constant columns), the
            demand and the state columns every time. A writable, contiguous float64 buffer (a numpy row, or a
            ``memoryview`` of one, the cheapest) is written with one ``struct`` call per block of columns.

        past_made : bool, default False
            Whether the stretch may go on past a first tick whose intake made frames (see below): the caller checks
            that every other node only latches them (:meth:`latches_only`), takes them with
            :meth:`take_made_at_intake` after a stretch of more than one tick and delivers them after it.
        through_ms : bool, default False
            The caller can run the 1 kHz tasks of a whole millisecond inside the stretch (:meth:`quiet_whole_ms`,
            after the loop has run that tick and before the next): the stretch may then go past the next whole
            millisecond, up to the one after it (included), when those tasks change nothing the rest of the
            stretch reads (:meth:`_passes_whole_ms`: current mode running, or the power stage off).

        The frames latched for the tick at ``now_us`` are taken in first, as the tick itself would take them in
        (the caller has delivered everything due at that tick); if they leave anything to do, the tick is not
        quiet and runs the ordinary way. The frames they make are that tick's first either way: the ordinary
        tick sends them first, :meth:`end_quiet_ticks` returns them first; the stretch is then one tick long (they
        reach the other nodes at the next tick, delivered as usual), unless ``past_made``
        (:attr:`made_at_intake`).

        Returns
        -------
        int
            0 if the tick at ``now_us`` is not quiet, else the number of quiet ticks, at most ``max_ticks`` and
            never past the next whole millisecond (which may be the last of them), or with ``through_ms`` the one
            after it.
        """
        free = len(row) == FREE_QUIET_FIELDS
        # The cheap checks first (not the drive's next tick, the other kind of shaft, a tick paused at the port).
        if (
            now_us != self._next_tick_us
            or free is self._external_shaft
            or self._port_tick_us is not None
            or not self._booted
        ):
            return 0
        if self._inbound:
            # The frames due at this tick are taken in now, as the tick's first step would (_tick_to_port); the
            # checks below see what they did. The frames they make (the TxPDOs a SYNC triggers) go out at this
            # tick either way: first among this tick's frames, from end_quiet_ticks or from the ordinary tick (the
            # intake appends them to `_dispatched`, which nothing it calls replaces).
            self._take_inbound(now_us, self._dispatched)
            if self._inbound:
                return 0  # frames stamped later (the tick runs the ordinary way; they wait as they would)
        if self._quick_stop_ramp is not None:
            return 0
        # `nmt.commands_pending or sdo.has_work or emcy.pending`, their looks written out (three calls less)
        sdo = self.sdo
        if self.nmt._pending or sdo._requests or sdo._transfer is not None or self.emcy._pending:
            return 0
        revision = self.store.revision
        if revision != self._tick_revision:
            # What the frames wrote (a synchronous RxPDO applied at the SYNC, say): re-read now, as the tick's
            # current-loop step would first thing (_drive_step); nothing else can change the store before it.
            self._refresh_tick_parameters(revision)
        load_nm = self.load_torque_nm
        if free and type(load_nm) is not float and type(load_nm) is not int:
            return 0  # e.g. a numpy scalar, whose arithmetic with floats may differ from float64's
        sm = self.state_machine
        state = sm.state
        if state in _RAMP_STATES:
            return 0
        powered = state in _POWER_STATES
        power_stage = self.power_stage
        supply_v = power_stage.supply_voltage_v
        if powered and not supply_v > 0.0:
            return 0
        heartbeat = self.heartbeat
        guarding = self.guarding
        if heartbeat.restart_pending or guarding.rtr_pending:
            return 0
        # The horizon: up to the next whole millisecond, that tick included (its 1 kHz tasks run after its current
        # loop, in end_quiet_ticks), or past it up to the following one if the caller runs its tasks in between
        # (through_ms), and before every service's next deadline.
        first_ms_us = now_us + -now_us % SLOW_TICK_US  # now_us is a tick's time, a multiple of TICK_US
        horizon_us = first_ms_us + TICK_US
        # `_current_demand`, written out (the demand of a power state; off, the loop does not use it)
        current_mode = self._mode_value == _CURRENT_MODE and state is _ST_OPERATION_ENABLED
        if current_mode:
            demand_a = self._current_set_value_a
        elif state is _ST_MEASURE_INIT:
            demand_a = 0.0
        else:
            demand_a = self.regulator_demand_a
        if through_ms and max_ticks * TICK_US > horizon_us - now_us:
            # `_passes_whole_ms`, written out, on the supply read above (`_supply_code`'s window)
            if (
                (not powered or (current_mode and self._running_mode is _MODE_CURRENT))
                and self._inputs is None
                and not self._limit_switch_latched
            ):
                config = self.config
                if supply_v < config.undervoltage_v:
                    supply_code: int | None = _UNDER_VOLTAGE
                elif supply_v > config.overvoltage_v:
                    supply_code = _OVER_VOLTAGE
                else:
                    supply_code = None
                if supply_code == self._supply_error:
                    horizon_us += SLOW_TICK_US
        deadline_us = heartbeat.next_us
        if deadline_us is not None and deadline_us < horizon_us:
            horizon_us = deadline_us
        deadlines = self.heartbeat_consumer.deadlines_us
        if deadlines:
            horizon_us = min(horizon_us, min(deadlines.values()))
        deadline_us = guarding.life_deadline_us
        if deadline_us is not None and deadline_us < horizon_us:
            horizon_us = deadline_us
        ticks = -(-(horizon_us - now_us) // TICK_US)
        if ticks > max_ticks:
            ticks = max_ticks
        if self._dispatched and ticks > 1 and not past_made:
            # Frames sent at this tick reach the other nodes at the next one, where they are delivered as usual.
            ticks = 1
        if ticks <= 0:
            return 0
        # `sm.settled_through`, written out for the usual case: Operation Enabled (neither deferring nor unsettled),
        # time going forward, no controlword latched or one found idle before (a cyclic host's rewrite).
        taken_us = sm._now_us
        if (
            state is _ST_OPERATION_ENABLED
            and taken_us is not None
            and taken_us <= now_us
            and (not sm._command_pending or sm._idle_commands.get((state, sm._controlword)) is True)
        ):
            deadline_us = sm._deadline_us
            if deadline_us is not None and deadline_us <= now_us + (ticks - 1) * TICK_US:
                return 0
        elif not sm.settled_through(now_us, now_us + (ticks - 1) * TICK_US):
            return 0
        if not self.pdo.idle_through(self.nmt.state is _NMT_OPERATIONAL, _QUIET_STABLE_OBJECTS):
            return 0
        # The whole millisecond this stretch passes (its 1 kHz tasks for quiet_whole_ms), if it does.
        self._quiet_pass_us = first_ms_us if first_ms_us < now_us + (ticks - 1) * TICK_US else None
        self._quiet_pass_current = powered  # passing it powered: current mode running (_passes_whole_ms)
        motor = self.motor
        i2t = self.i2t
        controller = self.current_controller
        # Powered, the tick's limit_a caches the decay for the time constant first; off, update uses the cached.
        # (`decay_for` and `sample_gains` written out where the decay is cached for the time constant already)
        if powered:
            tau_s = self._thermal_time_constant_s
            decay = i2t._decay if tau_s == i2t._tau_s else i2t.decay_for(tau_s)
        else:
            decay = i2t._decay  # the `decay` property
        kp, ki_t = controller._kp_v_per_a, controller._ki_t_v_per_a
        # The constants (columns 1-14, and a free shaft's from 30 on) are written again only when the row or one of
        # the objects they come from is another one (float objects are immutable, and the motor's coefficients are
        # fixed when it is made); the caller hands each drive its own row each time, and the kernels leave the
        # constant columns as they are. The key holds the row, so that its identity cannot pass to another object.
        # Compared item by item with `is` (the layout of `key` below; equal values are not enough: -0.0 == 0.0), which
        # costs a quarter of building the key and comparing it with all(map(is_, ...)).
        peak_a, continuous_a, k_t = self._peak_current_a, self._continuous_current_a, self._torque_constant_nm_a
        overcurrent_a, stops = self._overcurrent_a, self._stops_rad
        old = self._quiet_key
        if (
            old is None
            or row is not old[0] or peak_a is not old[1] or continuous_a is not old[2] or decay is not old[3]
            or kp is not old[4] or ki_t is not old[5] or supply_v is not old[6] or motor is not old[7]
            or k_t is not old[8] or overcurrent_a is not old[9] or load_nm is not old[10] or stops is not old[11]
        ):  # fmt: skip
            key = (row, peak_a, continuous_a, decay, kp, ki_t, supply_v, motor, k_t, overcurrent_a, load_nm, stops)
            self._write_quiet_constants(row, key, free)
        row[0] = demand_a
        # The state columns, packed straight into the row (another kind of row: through a buffer of bytes).
        buffer = row is self._quiet_buffer
        target = row if buffer else bytearray(_Q_FREE_OFFSET)
        _Q_STATE_STRUCT.pack_into(
            target,  # type: ignore[arg-type]
            _Q_STATE_OFFSET,
            motor.current_a,
            self.current_averager.current_a,
            controller.integrator_v,
            1.0 if controller.saturated else 0.0,
            1.0 if power_stage.saturated else 0.0,
            i2t.mean_square_a2,
            1.0 if i2t.active else 0.0,
            motor.omega_rad_s,
            motor.angle_rad,
            motor.current_a,
            self.current_demand_a,
            self._current_limit_a,
            self._shaft_torque_nm,
            1.0 if current_mode else 0.0,
            1.0 if powered else 0.0,
        )
        if not buffer:
            row[_Q_CURRENT:_Q_FREE_CONSTANTS] = _Q_STATE_STRUCT.unpack_from(target, _Q_STATE_OFFSET)
        return ticks

    def _write_quiet_constants(self, row: MutableSequence[float], key: tuple[object, ...], free: bool) -> None:
        """Write the constant columns of ``row`` (:meth:`begin_quiet_ticks`); ``key``: what they come from."""
        motor = self.motor
        _, peak_a, continuous_a, decay, kp, ki_t, supply_v, _, k_t, overcurrent_a, load_nm, stops = key
        constants = (
            peak_a, continuous_a, decay, kp, ki_t, supply_v, *motor.electrical_coefficients, k_t, overcurrent_a,
            CurrentAverager.COEFFICIENT,
        )  # fmt: skip
        buffer = row is self._quiet_buffer or _is_float64_buffer(row)
        if buffer:
            _Q_CONSTANTS_STRUCT.pack_into(row, 8, *constants)  # type: ignore[arg-type]
        else:
            row[1:_Q_CURRENT] = constants
        if free:
            shaft = (
                load_nm,
                *motor.step_coefficients,
                *motor.open_circuit_coefficients,
                0.0 if stops is None else 1.0,
                -math.inf if stops is None else stops[0],  # type: ignore[index]
                math.inf if stops is None else stops[1],  # type: ignore[index]
            )
            if buffer:
                _Q_FREE_STRUCT.pack_into(row, _Q_FREE_OFFSET, *shaft)  # type: ignore[arg-type]
            else:
                row[_Q_FREE_CONSTANTS:] = shaft
        self._quiet_key = key
        self._quiet_buffer = row if buffer else None

    @property
    def made_at_intake(self) -> list[CanFrame]:
        """The frames the intake of :meth:`begin_quiet_ticks` made at the stretch's first tick (a SYNC's TxPDOs),
        not handed over yet (usually empty); :meth:`end_quiet_ticks` returns them first. The list itself: read it,
        do not change it."""
        return self._dispatched

    def take_made_at_intake(self) -> list[CanFrame]:
        """Hand over :attr:`made_at_intake` (a stretch of more than one tick, ``past_made``): the caller sends them
        as the first tick's, and :meth:`end_quiet_ticks` returns only the last tick's frames."""
        out = self._dispatched
        if out:
            self._dispatched = []
        return out

    def looked_at_ids(self) -> frozenset[int]:
        """The identifiers this drive does more with than count a frame as ignored, in its present state (the fixed
        NMT, error-control and SDO ones, the SYNC's, its PDOs'): :meth:`latches_only` is true for a frame on any other.
        """
        # _wanted_ids's own looks, without its call while the PDOs stay as they were and the store did or its SYNC
        # identifier (re-read by the tick's parameters for this revision, as _wanted_ids would) is the one found
        cached = self._wanted
        found = cached[2]
        if cached[1] is self.pdo.can_ids:
            revision = self.store.revision
            if cached[0] == revision or (self._tick_revision == revision and found[0] == self._sync_can_id):
                return found[1]
        return self._wanted_ids()[1]

    def latch_state(self) -> tuple[object, object]:
        """What :meth:`latches_only` answers from besides the frame, as objects replaced when they change: the SYNC's
        and the looked-at identifiers (a new tuple when the SYNC COB-ID or the PDO configuration changes, whose
        lookups the PDO service rebuilds with it) and the NMT state. While both are the same objects, the same frame
        (identifier, length, flags) gets the same answer."""
        cached = self._wanted  # _wanted_ids's own looks without its call, as in looked_at_ids
        found = cached[2]
        if cached[1] is self.pdo.can_ids:
            revision = self.store.revision
            if cached[0] == revision or (self._tick_revision == revision and found[0] == self._sync_can_id):
                return found, self.nmt.state
        return self._wanted_ids(), self.nmt.state

    def latches_only(self, frame: CanFrame) -> bool:
        """Whether taking ``frame`` in would only count it as ignored or latch it for the next SYNC.

        Such a frame may reach the drive in the middle of a stretch of quiet ticks (:meth:`begin_quiet_ticks`):
        taking it in at any of the stretch's ticks, or at its last (:meth:`end_quiet_ticks` does, before that
        tick's 1 kHz tasks), comes to the same: nothing in the stretch reads what it changes (the count of
        ignored frames, an RxPDO's buffer that the next SYNC applies). True for another node's PDO and every
        frame this drive does not look at, a synchronous RxPDO of full length (:meth:`PdoService.latches_only
        <epos.cia301.pdo.PdoService.latches_only>`), a SYNC outside NMT Operational or with more than one byte,
        and any frame but NMT in NMT Stopped; False for the rest (NMT, error control, SDO, a SYNC that triggers
        TxPDOs, an asynchronous RxPDO). A pure query, in the drive's present state (as :meth:`_dispatch` would
        judge it now; a quiet stretch changes none of what it looks at).
        """
        if frame.extended or frame.error:
            return True
        can_id = frame.can_id
        sync_id, wanted = self._wanted_ids()
        if can_id not in wanted:
            return True
        if can_id in self._control_ids:
            return False
        state = self.nmt.state
        if state is _NMT_STOPPED:
            return True
        if can_id == sync_id and not frame.rtr:
            return len(frame.data) > 1 or state is not _NMT_OPERATIONAL
        if state is _NMT_OPERATIONAL:
            pdo = self.pdo
            if can_id in pdo.can_ids:
                return pdo.latches_only_operational(frame)  # latches_only(frame), the flags and the state checked
        return True

    def end_quiet_ticks(self, now_us: int, ticks: int, row: Sequence[float]) -> list[CanFrame]:
        """Take back the state of ``ticks`` quiet ticks run from ``now_us`` on (:meth:`begin_quiet_ticks`).

        The result is the frames of the stretch's last tick, in the order that tick would send them: first those
        that taking in the frames made (:meth:`begin_quiet_ticks`: a stretch of one tick then, or a longer one whose
        caller took them with :meth:`take_made_at_intake`), then, if the tick
        is at a whole millisecond, those of the rest of that tick, which runs here on the state taken back (as the
        tick's own steps 7-8 would: the 1 kHz tasks on the shaft after the tick, then the services); stamped with
        that tick's time. Usually ``[]``.

        Nothing happens for ``ticks == 0``. ``row`` has the layout :meth:`begin_quiet_ticks` filled (the same
        object, or a copy such as its ``tolist()``); only its :data:`QUIET_LAYOUT` columns are read (a copy of a
        free shaft's row may stop there). The shaft's
        angle and speed in it are, for an external shaft, those the external model set after the last tick (as
        :meth:`set_shaft_state` would), for the free shaft those its own steps reached; a free shaft's
        ``torque_nm`` column holds the value it was given (the free motor step does not use it).

        Frames received during the stretch (a caller that hands over, between the ticks, only frames
        :meth:`latches_only` accepts) are taken in here if stamped by the last tick, before its 1 kHz tasks.

        A stretch granted past a whole millisecond (``through_ms``) must have had that millisecond's 1 kHz tasks run
        (:meth:`quiet_whole_ms`) if it ran past it; else this raises ``RuntimeError``. If it ended at that tick, its
        tasks are not run again here (the rest of the tick is).
        """
        if ticks <= 0:
            return []
        if row is self._quiet_buffer:
            columns: Sequence[float] = _Q_STATE_STRUCT.unpack_from(row, _Q_STATE_OFFSET)  # type: ignore[arg-type]
        else:
            columns = row[_Q_CURRENT:_Q_FREE_CONSTANTS]
        (
            current_a, average_a, integrator_v, pi_saturated, ps_saturated, mean_square_a2, i2t_active, omega_rad_s,
            angle_rad, sample_a, demand_a, limit_a, torque_nm, current_mode, powered,
        ) = columns  # fmt: skip
        last_us = now_us + (ticks - 1) * TICK_US
        passed_us = self._quiet_pass_us
        if passed_us is not None:
            self._quiet_pass_us = None
            if passed_us < last_us:
                raise RuntimeError(
                    f"node {self.node_id}: a quiet stretch ran past t = {passed_us} us without that millisecond's "
                    "1 kHz tasks (quiet_whole_ms)"
                )
        # The state machine's and the PDO service's take_time, written out for the usual case (Operation Enabled, time
        # going forward); their own methods for the rest (and their errors).
        sm = self.state_machine
        taken_us = sm._now_us
        if sm._state is _ST_OPERATION_ENABLED and taken_us is not None and taken_us <= last_us:
            sm._now_us = last_us
            if sm._command_pending:  # a latched controlword that changes nothing (settled_through): consumed
                sm._command_pending = False
                sm._fault_reset_edge = False
        else:
            sm.take_time(last_us)
        pdo = self.pdo
        if self.nmt.state is _NMT_OPERATIONAL and pdo._now_us <= last_us:
            pdo._now_us = last_us
            pdo._operational = True
        else:
            pdo.take_time(last_us, self.nmt.state is _NMT_OPERATIONAL)
        motor = self.motor
        motor.current_a = current_a
        motor.omega_rad_s = omega_rad_s
        motor.angle_rad = angle_rad
        self.current_averager.current_a = average_a
        controller = self.current_controller
        controller.integrator_v = integrator_v
        controller.saturated = pi_saturated != 0.0
        power_stage = self.power_stage
        i2t = self.i2t
        i2t.mean_square_a2 = mean_square_a2
        i2t.active = i2t_active != 0.0
        self.current_sample_a = sample_a
        self.current_demand_a = demand_a
        self._shaft_torque_nm = torque_nm
        if powered != 0.0:
            power_stage.enabled = True
            power_stage.saturated = ps_saturated != 0.0
            if current_mode != 0.0:
                self.regulator_demand_a = demand_a
            self._current_limit_a = limit_a
            self._overcurrent_latched = False
        else:
            power_stage.enabled = False  # the winding open: no current, no torque (as _drive_step)
        self._next_tick_us = last_us + TICK_US
        if self._inbound:
            # Frames that reached the drive inside the stretch (hil.scheduler's run_quiet on a timed medium hands
            # over only those latches_only accepts): counted or latched now, before the last tick's 1 kHz tasks,
            # which is as good as at their own ticks. Later ones wait for their tick.
            made: list[CanFrame] = []
            self._take_inbound(last_us, made)
            if made:
                raise RuntimeError(
                    f"node {self.node_id}: a frame taken in at the end of a quiet stretch made frames: it was not "
                    "one that latches_only accepts"
                )
        out = self._dispatched  # the frames the first tick's intake made (a one-tick stretch): first, as there
        if out:
            self._dispatched = []
        elif last_us % SLOW_TICK_US:
            return []
        else:
            out = []
        if last_us % SLOW_TICK_US == 0:
            self._tick_from_port(last_us, out)
        return out

    # -- faults -----------------------------------------------------------------------------

    def report_error(self, code: int) -> None:
        """A device error: EMCY, error register and history, and the fault reaction."""
        error = lookup(code)
        self.emcy.report(code, int(error.register))
        if error.reaction is not Reaction.NONE:
            self.state_machine.raise_fault(quick_stop=error.reaction is Reaction.QUICK_STOP)

    # -- sans-I/O contract ------------------------------------------------------------------

    def receive(self, frame: CanFrame) -> None:
        """Latch a frame from the bus; it is processed at the first tick at or after its timestamp."""
        self._inbound.append(frame)

    def next_deadline_us(self) -> int | None:
        """The drive's current loop runs every tick, so the next tick is always due."""
        return self._next_tick_us

    def advance(self, now_us: int) -> list[CanFrame]:
        """Run every tick up to ``now_us`` and return the frames to send, in order."""
        out: list[CanFrame] = []
        if self._port_tick_us is not None:
            self._finish_paused_tick(out)
        while self._next_tick_us <= now_us:
            tick_us = self._next_tick_us
            self._tick_to_port(tick_us, out)
            self._tick_from_port(tick_us, out)
            self._next_tick_us = tick_us + TICK_US
        return out

    # -- one tick ---------------------------------------------------------------------------

    def _boot(self, now_us: int, command: NmtCommand | None, out: list[CanFrame]) -> None:
        """Power-on, reset node or reset communication, then boot-up to pre-operational."""
        if command is NmtCommand.RESET_COMMUNICATION:
            self.store_restore.load_communication()
        else:
            self.store_restore.load_all()
            self.state_machine.reset()
            self.state_machine.boot(now_us)
            self.current_controller.reset()
            self.i2t.reset()
            self._apply_current_gains()
            self._apply_encoder()  # also applies the 0x60F9 / 0x60FB gains
            self._stop_regulators()
            self._position_offset_qc = self.encoder.count(self.motor.angle_rad)
            self.emcy.reset()
            self.position_referenced = False
            self.interpolated_position.buffer_clear(0)
            self._supply_error = None
            self._overcurrent_latched = False
            self._limit_switch_latched = 0
            self._soft_limit_latched = False
            self._previous_count = None
        # EPOS2-UNCONFIRMED: initialisation takes no simulated time; the boot-up frame goes
        # out in the tick that carries out the reset (the real drive needs some ms).
        self.sdo.reset()
        self.pdo.configure()
        self.guarding.reset()
        self.heartbeat_consumer.reset()
        self.nmt.state = _NMT_PRE_OPERATIONAL
        self._booted = True
        out.append(CanFrame(NMT_ERROR_CONTROL_BASE + self.node_id, b"\x00", timestamp_us=now_us))
        self.heartbeat.start(now_us)

    def _dispatch(self, frame: CanFrame, sync_id: int, now_us: int, out: list[CanFrame]) -> None:
        """Take one frame in (``sync_id``: the SYNC identifier now, from :meth:`_wanted_ids`)."""
        state = self.nmt.state
        if frame.extended or frame.error:
            self.frames_ignored += 1
            return
        can_id = frame.can_id
        # Checked in this order: NMT, error control (own guarding RTR, others' heartbeats), SDO, SYNC, the PDOs.
        # The first three have fixed identifiers (`_control_ids`): most frames (SYNC, PDOs, other nodes' PDOs)
        # skip them with one look-up.
        if can_id in self._control_ids:
            if can_id == NMT_COB_ID:
                if not frame.rtr:
                    self.nmt.receive(frame.data)
                    # Carried out at once, in arrival order: a PDO, SYNC or SDO request that follows
                    # an NMT command in the same tick sees the new state, as on the real bus; the SDO
                    # requests that came before it are answered first, in the state they came in.
                    commands = self.nmt.take_commands()
                    if commands and self.sdo.requests_pending:
                        out.extend(self.sdo.process_requests(now_us, enabled=state is not _NMT_STOPPED))
                    for command in commands:
                        self._nmt_command(command, now_us, out)
                return
            if can_id == self._error_control_id:
                if frame.rtr:
                    self.guarding.receive_rtr()
                return
            if NMT_ERROR_CONTROL_BASE < can_id <= NMT_ERROR_CONTROL_BASE + 127:
                if not frame.rtr and frame.data:
                    self.heartbeat_consumer.heartbeat_received(can_id - NMT_ERROR_CONTROL_BASE, now_us)
                return
            # The SDO request identifier.
            if state is not _NMT_STOPPED and not frame.rtr:
                self.sdo.receive(frame)
            return
        if state is _NMT_STOPPED:
            return
        if can_id == sync_id and not frame.rtr:
            # CiA 301: a SYNC carries no data, or 1 byte with the SYNC counter.
            # EPOS2-UNCONFIRMED: a frame of 2..8 bytes on the SYNC COB-ID is not a SYNC and is ignored without
            # EMCY (the EPOS2 has no 0x1019 and its error table no 0x8240 "unexpected SYNC data length").
            if len(frame.data) > 1:
                self.frames_ignored += 1
            elif state is _NMT_OPERATIONAL:
                out.extend(self.pdo.on_sync(now_us))
            return
        if state is _NMT_OPERATIONAL and can_id in self.pdo.can_ids:  # pdo.handles(frame), the flags checked above
            self.pdo.receive_operational(frame)  # receive(frame), the flags and the NMT state checked above
            return
        self.frames_ignored += 1

    def _take_inbound(self, now_us: int, out: list[CanFrame]) -> None:
        """Dispatch the latched frames due at ``now_us`` (stamped no later), in arrival order; later ones wait.

        Called with frames latched (``_inbound`` not empty). What :meth:`_dispatch` would do with each, with the
        host cycle's frames handled here without its call: a frame on no identifier it looks at (``_wanted_ids``)
        is counted as ignored, and in NMT Operational a SYNC of at most one byte (:meth:`PdoService.on_sync`) and a
        data frame or remote request on a PDO identifier (:meth:`PdoService.receive_operational`) go straight to
        the PDO service, once the fixed identifiers (``_control_ids``) are ruled out; every other frame (NMT, error
        control, SDO, extended, error and remote SYNC frames, any frame outside Operational) goes through
        ``_dispatch``.

        A single frame due (a timed medium hands most over on their own) is taken in without the rest of the set-up
        when it is on no identifier looked at (another node's PDO: counted) or, in NMT Operational, on a PDO
        identifier (latched by the PDO service) or a SYNC (the PDO service's TxPDOs).
        """
        inbound = self._inbound  # changed in place only: `receive` may be its append (__init__)
        if len(inbound) == 1:
            frame = inbound[0]
            if frame.timestamp_us <= now_us and not frame.extended and not frame.error:
                can_id = frame.can_id
                sync_id, wanted = self._wanted_ids()
                if can_id not in wanted:
                    inbound.clear()
                    if self.nmt.state is not _NMT_STOPPED:  # as below: stopped, `_dispatch` does not count them
                        self.frames_ignored += 1
                    return
                if can_id not in self._control_ids and self.nmt.state is _NMT_OPERATIONAL:
                    if can_id != sync_id:
                        inbound.clear()
                        self.pdo.receive_operational(frame)  # as below
                        return
                    if not frame.rtr and len(frame.data) <= 1:  # a SYNC alone, the host cycle's: as below
                        inbound.clear()
                        frames = self.pdo.on_sync(now_us)
                        if frames:
                            out += frames
                        return
        # Usually every frame latched is due (a loop that stops at the first one that is not costs less than max()
        # over the stamps for the few frames of a tick).
        for frame in inbound:
            if frame.timestamp_us > now_us:
                due = [f for f in inbound if f.timestamp_us <= now_us]
                inbound[:] = [f for f in inbound if f.timestamp_us > now_us]
                break
        else:
            due = inbound.copy()
            inbound.clear()
        # The identifiers are kept for the SYNC identifier and the PDO configuration they come from. A frame that does
        # more than latch may change either, or the NMT state: they are looked at again before the next frame, if any
        # (`_wanted_ids` costs one comparison while the store and the PDO configuration stay as they were).
        nmt = self.nmt
        pdo = self.pdo
        control_ids = self._control_ids
        sync_id, wanted = self._wanted_ids()
        stale = False
        ignored = 0  # added at the end: nothing `_dispatch` does reads the count
        state = nmt.state  # only `_dispatch` changes it
        for frame in due:
            if stale:
                sync_id, wanted = self._wanted_ids()
                state = nmt.state
                stale = False
            can_id = frame.can_id
            if can_id not in wanted:
                # Counted as `_dispatch` counts it: an extended or error frame in any state (it does nothing else with
                # one), any other outside NMT Stopped.
                if state is not _NMT_STOPPED or frame.extended or frame.error:
                    ignored += 1
                continue
            if state is _NMT_OPERATIONAL and can_id not in control_ids and not frame.extended and not frame.error:
                # `_dispatch`'s SYNC and PDO branches, its checks made above (the identifier is the SYNC's or, being
                # wanted, a PDO's).
                if can_id != sync_id:
                    pdo.receive_operational(frame)
                    # Latching changes neither the store nor the PDO configuration nor the NMT state: no look again.
                    continue
                if not frame.rtr and len(frame.data) <= 1:
                    frames = pdo.on_sync(now_us)
                    if frames:
                        out += frames
                    stale = True
                    continue
            self._dispatch(frame, sync_id, now_us, out)
            stale = True
        if ignored:
            self.frames_ignored += ignored

    def _wanted_ids(self) -> tuple[int, frozenset[int]]:
        """The SYNC identifier, and the identifiers `_dispatch` does more with than count the frame as ignored (the
        NMT state aside): kept for the store revision and the PDO identifiers they were found for, and the set for
        the SYNC identifier and PDO identifiers it was made of (most changes of the store leave 0x1005 as it was)."""
        can_ids = self.pdo.can_ids
        revision = self.store.revision
        cached = self._wanted
        if cached[0] == revision and cached[1] is can_ids:
            return cached[2]
        # The SYNC COB-ID (0x1005's 11 bits): cached with the tick's stored values, read while they are stale.
        if self._tick_revision == revision:
            sync_id = self._sync_can_id
        else:
            sync_id = int(self.store.stored(_OD_COB_ID_SYNC)) & 0x7FF
        found = cached[2]
        if found[0] != sync_id or cached[1] is not can_ids:
            found = (sync_id, self._control_ids | can_ids | {sync_id})
        self._wanted = (revision, can_ids, found)
        return found

    def _tick_to_port(self, now_us: int, out: list[CanFrame]) -> None:
        """Steps 1-6 of the tick at ``now_us`` (module docstring): up to the mechanical port."""
        if not self._booted:
            self._boot(now_us, None, out)

        # Frames due at this tick, in arrival order (usually all of those latched); those begin_quiet_ticks took in
        # at this tick already, the frames they made first.
        if self._dispatched:
            out += self._dispatched
            self._dispatched = []
        if self._inbound:
            self._take_inbound(now_us, out)

        # The SDO server has work only with a request latched or a transfer open (its time-out).
        sdo = self.sdo
        if sdo.has_work:
            out.extend(sdo.advance(now_us, enabled=self.nmt.state is not _NMT_STOPPED))

        nmt = self.nmt
        if nmt.commands_pending:
            for command in nmt.take_commands():
                self._nmt_command(command, now_us, out)

        self._drive_step(now_us)

    def _tick_from_port(self, now_us: int, out: list[CanFrame]) -> None:
        """Steps 7-8 of the tick at ``now_us``: the 1 kHz tasks on the shaft after the tick, then the outputs."""
        if now_us % SLOW_TICK_US == 0 and self._slow_done_us != now_us:
            self._one_khz(self.motor.angle_rad)

        nmt_state = self.nmt.state
        frames = self.pdo.advance(now_us, nmt_state is _NMT_OPERATIONAL)
        if frames:
            out += frames
        # The error-control services are called only when they have something to do (their state says so);
        # on the other ticks their advance would return nothing and change nothing.
        consumer = self.heartbeat_consumer
        if consumer.deadlines_us:
            consumer.advance(now_us)
        # Guarding before EMCY, so that a life-guarding error goes out in the tick that detects it.
        guarding = self.guarding
        answers = None
        if guarding.rtr_pending or guarding.life_deadline_us is not None:
            answers = guarding.advance(now_us, nmt_state)
        emcy = self.emcy
        if emcy.pending:
            out += emcy.advance(now_us, enabled=nmt_state is not _NMT_STOPPED)
        heartbeat = self.heartbeat
        due_us = heartbeat.next_us
        if heartbeat.restart_pending or (due_us is not None and now_us >= due_us):
            out += heartbeat.advance(now_us, nmt_state)
        if answers:
            out += answers

    def _one_khz(self, angle_rad: float) -> None:
        """The 1 kHz tasks of a tick at a whole millisecond, on the shaft at ``angle_rad`` after its current loop."""
        count = self.encoder.count(angle_rad)
        self.velocity_meter.update(count)
        self._check_supply()
        self._slow_step(count)
        self._previous_count = count

    def quiet_whole_ms(self, t_us: int, angle_rad: float) -> None:
        """The 1 kHz tasks of the whole millisecond ``t_us`` inside a stretch of quiet ticks that goes past it.

        For a caller that asked :meth:`begin_quiet_ticks` for such a stretch (``through_ms``) and was given one: it
        calls this once its compiled loop has run the tick at ``t_us`` (before the next, or after the stretch's last
        tick, but before :meth:`end_quiet_ticks`), with the shaft's angle after that tick (the row's ``angle_rad``
        column then, as :class:`hil.cosim.CoSimulation` works it out again). begin_quiet_ticks grants such a stretch
        only when those tasks change nothing the current loop, the PDOs or the services read in the rest of it
        (current mode running, or the power stage off; no digital inputs; the supply inside its window), so running
        them here, on the state of the stretch's start, is running them at their tick. :meth:`end_quiet_ticks` then
        does not run them again.

        Raises
        ------
        RuntimeError
            If ``t_us`` is not the whole millisecond the stretch was granted to pass.
        """
        if t_us != self._quiet_pass_us:
            raise RuntimeError(
                f"node {self.node_id}: no quiet stretch was granted past the whole millisecond t = {t_us} us"
            )
        self._quiet_pass_us = None
        if self._quiet_pass_current:
            self._one_khz_current(angle_rad)
        else:
            self._one_khz(angle_rad)
        self._slow_done_us = t_us

    def _one_khz_current(self, angle_rad: float) -> None:
        """:meth:`_one_khz` where :meth:`_passes_whole_ms` let a stretch pass the millisecond powered: Operation Enabled,
        current mode running, no digital inputs nor limit-switch latch, the supply in the window it was in. What
        `_one_khz` does then, without what changes nothing: the supply check reports nothing new, and `_slow_step`
        takes its current-mode branch (0x2030 is the current loop's own demand). The encoder's count and the velocity
        meter's update are written out (the same integer arithmetic, :mod:`epos.motor.encoder`'s), the meter's own
        method kept for a first sample."""
        encoder = self.encoder
        count = math.floor(angle_rad * encoder.counts_per_rad)  # IncrementalEncoder.count
        if encoder.inverted:
            count = -count
        meter = self.velocity_meter
        previous = meter._previous_count
        if previous is None:
            meter.update(count)
        else:  # VelocityMeter.update: wrap_int32 of the difference, then the quotients truncated toward zero
            meter._previous_count = count
            delta = (count - previous + _INT32_HALF) % _INT32_SPAN - _INT32_HALF
            period_us = meter.period_us
            numerator = delta * 60_000_000
            denominator = meter.counts_per_turn * period_us
            meter.rpm = numerator // denominator if numerator >= 0 else -(-numerator // denominator)
            numerator = delta * 1_000_000
            meter.qc_per_s = numerator // period_us if numerator >= 0 else -(-numerator // period_us)
        self._slow_sample += 1
        position_rad = (count - self._position_offset_qc) * self._rad_per_qc
        self.position_actual_rad = position_rad
        self._regulator = _CURRENT
        self.position_demand_rad = position_rad
        self.velocity_demand_rad_s = 0.0
        self.following_error_rad = 0.0
        self._previous_count = count

    def _passes_whole_ms(self, powered: bool, current_mode: bool) -> bool:
        """Whether a quiet stretch may run past a whole millisecond, with its 1 kHz tasks run in between on the state of
        the stretch's start (:meth:`quiet_whole_ms`): they then change nothing that the current loop, the statusword
        or the services read later in the stretch.

        Powered, only in current mode already running (the regulators are idle; a mode starting would reset
        latches the statusword shows); the power stage off, the regulators' demand is not used. No digital
        inputs (they are read from the shaft and may switch), and the supply check would report nothing new.
        """
        if powered and not (current_mode and self._running_mode is _MODE_CURRENT):
            return False
        if self._inputs is not None or self._limit_switch_latched:
            return False
        return self._supply_code() == self._supply_error

    def _nmt_command(self, command: NmtCommand, now_us: int, out: list[CanFrame]) -> None:
        if command in (NmtCommand.RESET_NODE, NmtCommand.RESET_COMMUNICATION):
            self.nmt.drop_commands()
            self._boot(now_us, command, out)
            return
        new_state = {
            NmtCommand.START: _NMT_OPERATIONAL,
            NmtCommand.STOP: _NMT_STOPPED,
            NmtCommand.ENTER_PRE_OPERATIONAL: _NMT_PRE_OPERATIONAL,
        }[command]
        entering = new_state is _NMT_OPERATIONAL and self.nmt.state is not _NMT_OPERATIONAL
        self.nmt.state = new_state
        if entering:
            self.pdo.on_enter_operational(now_us)

    def _refresh_tick_parameters(self, revision: int) -> None:
        """Re-read the stored values the 10 kHz tick uses (after any change of the store, ``store.revision``)."""
        # The values derive from these alone: most changes of the store are elsewhere, or of 0x2030 only (a
        # cyclic host's every RxPDO), which is read on its own; the other five only when the store's count of
        # their changes (``watched_revision``, `ObjectStore.watch`) has moved.
        current = self._read_current_set_value()
        if current != self._tick_current_raw:
            # ma_to_a(int(current)) inline (its divisor is _MA_PER_A's 1000): a cyclic host writes 0x2030 every cycle.
            self._current_set_value_a = (current if type(current) is int else int(current)) / _MA_PER_A
            self._tick_current_raw = current
        watched = self.store.watched_revision
        if watched != self._tick_watched_revision:
            raw = self._read_tick_values()
            if raw != self._tick_raw:
                mode, sync, peak, continuous, thermal = raw
                self._mode_value = int(mode)
                self._sync_can_id = int(sync) & 0x7FF
                self._peak_current_a = ma_to_a(int(peak))
                self._continuous_current_a = ma_to_a(int(continuous))
                self._thermal_time_constant_s = hundred_ms_to_s(int(thermal))
                self._tick_raw = raw
            self._tick_watched_revision = watched
        self._tick_revision = revision

    def _current_demand(self, state: State402) -> tuple[float, bool]:
        """The current loop's demand in a power state, before the limit, and whether current mode sets it."""
        if self._mode_value == _CURRENT_MODE and state is _ST_OPERATION_ENABLED:
            return self._current_set_value_a, True
        if state is _ST_MEASURE_INIT:
            return 0.0, False
        return self.regulator_demand_a, False

    def _drive_step(self, now_us: int) -> None:
        """CiA 402 state machine and the 10 kHz current loop for one tick.

        What it reads from the store is cached (:meth:`_refresh_tick_parameters`) and re-read only when the
        store has changed; the state machine is advanced only when it has something to do
        (:meth:`DeviceStateMachine.settled`).
        """
        revision = self.store.revision
        if revision != self._tick_revision:
            self._refresh_tick_parameters(revision)
        sm = self.state_machine
        state = sm.state
        # The quick stop and the quick-stop fault reaction ramp down with 0x6085 through the
        # velocity loop in every mode (`_quick_stop_step`); the state machine is told when the
        # ramp has ended. A fault reported since the last tick has already changed the state.
        if self._quick_stop_ramp is not None or state in _RAMP_STATES:
            self._track_quick_stop()
        mode = self._mode_value
        if not sm.settled(now_us):
            was_fault = state is _ST_FAULT
            ramp_done = self._quick_stop_ramp_done
            sm.advance(
                now_us,
                quick_stop_done=ramp_done,
                fault_reaction_done=ramp_done,
                enable_allowed=mode in IMPLEMENTED_MODES,
                fault_present=self._supply_error is not None,
            )
            state = sm.state
            if self._quick_stop_ramp is not None or state in _RAMP_STATES:
                self._track_quick_stop()
            if was_fault and state is not _ST_FAULT:
                self.emcy.clear()
                self._following_error_latched = False
            if self.store.revision != self._tick_revision:  # emcy.clear wrote 0x1001
                self._refresh_tick_parameters(self.store.revision)

        motor = self.motor
        self.current_sample_a = measured = motor.current_a
        self.current_averager.update(measured)
        if state in _POWER_STATES:
            # `_current_demand`, written out (this runs every tick).
            current_mode = mode == _CURRENT_MODE and state is _ST_OPERATION_ENABLED
            if current_mode:
                demand_a = self._current_set_value_a
            elif state is _ST_MEASURE_INIT:
                demand_a = 0.0
            else:
                demand_a = self.regulator_demand_a
            limit_a = self.i2t.limit_a(self._peak_current_a, self._continuous_current_a, self._thermal_time_constant_s)
            self._current_limit_a = limit_a
            # max(-limit_a, min(limit_a, demand_a)), with the same comparisons
            if not demand_a < limit_a:
                demand_a = limit_a
            if not demand_a > -limit_a:
                demand_a = -limit_a
            self.current_demand_a = demand_a
            if current_mode:
                self.regulator_demand_a = demand_a  # held if a quick stop takes over
            power_stage = self.power_stage
            power_stage.enabled = True
            voltage = self.current_controller.update(demand_a, measured, power_stage.supply_voltage_v)
            terminal_v = power_stage.terminal_voltage(voltage)
            if self._external_shaft:
                mean_a = motor.step_electrical(terminal_v, motor.omega_rad_s)
                self._shaft_torque_nm = self._torque_constant_nm_a * mean_a
            else:
                motor.step(terminal_v, self.load_torque_nm)
                if self._stops_rad is not None:
                    self._end_stops()
            if abs(motor.current_a) > self._overcurrent_a:
                # Hardware trip on the winding current, at 10 kHz (one compare per tick).
                if not self._overcurrent_latched:
                    self._overcurrent_latched = True
                    self.report_error(_OVER_CURRENT)
            else:
                self._overcurrent_latched = False
        else:
            self.current_demand_a = 0.0
            self.power_stage.enabled = False
            self.current_controller.reset()
            self.i2t.active = False
            if self._external_shaft:
                # The winding is open: no current, no torque (as step_open_circuit, without the shaft).
                motor.current_a = 0.0
                self._shaft_torque_nm = 0.0
            else:
                motor.step_open_circuit(self.load_torque_nm)
        self.i2t.update(measured)

    # -- the 1 kHz cascade --------------------------------------------------------------------

    def _stop_regulators(self) -> None:
        """Power off (or not yet in a mode): no regulator runs, the demands follow the actual state."""
        self._running_mode = None
        self._regulator = None
        self.regulator_demand_a = 0.0
        self.velocity_controller.reset()
        self.position_controller.reset()
        self.position_demand_rad = self.position_actual_rad
        self.velocity_demand_rad_s = 0.0
        self.acceleration_demand_rad_s2 = 0.0
        self.following_error_rad = 0.0

    def _use_regulator(self, kind: str) -> None:
        """Switch the current demand to another regulator without a jump: its integrator starts at the held demand."""
        if self._regulator == kind:
            return
        held_a = self.regulator_demand_a
        if kind == _VELOCITY:
            self.velocity_controller.reset(held_a)
        elif kind == _POSITION:
            self.position_controller.reset(held_a)
        self._regulator = kind

    def _slow_step(self, count: int) -> None:
        """The 1 kHz work after the velocity measurement: mode, regulator, following error, limits and switches.

        EPOS2-UNCONFIRMED: the position and velocity loops sample the encoder right after the current-loop
        step of the millisecond tick and their current demand acts from the next tick on, for 10 samples,
        with no further computation delay (maxon publishes the rates, not the timing within a period).
        """
        self._slow_sample += 1
        sm = self.state_machine
        rad_per_qc = self._rad_per_qc
        position_rad = (count - self._position_offset_qc) * rad_per_qc
        measured_rad_s = self.velocity_meter.qc_per_s * rad_per_qc
        self.position_actual_rad = position_rad
        inputs = self._digital_input_state() if self._inputs is not None else 0
        state = sm.state
        enabled = state is _ST_OPERATION_ENABLED  # sm.operation_enabled
        if not enabled and self.interpolated_position.active:
            self.interpolated_position.deactivate()  # re-enabling is needed before a restart ([IPM])
        if state in _RAMP_STATES:
            self._running_mode = None
            self._quick_stop_step(position_rad, measured_rad_s)
            return
        if not enabled:
            if self._regulator is not None or self._running_mode is not None:
                self._stop_regulators()
            self.position_demand_rad = position_rad
            return
        value = self._mode_value if self._tick_revision == self.store.revision else self._mode()
        mode = _MODE_BY_VALUE.get(value)
        if mode is None:
            mode = OperationMode(value)
        if mode is not self._running_mode:
            self._start_mode(mode, position_rad, measured_rad_s)
        if inputs & _LIMIT_BITS != self._limit_switch_latched:
            self._check_limit_switches(inputs, mode)
        if mode in _POSITION_MODES:
            self._position_step(mode, position_rad, count, inputs)
            if self.state_machine.operation_enabled and mode in _SOFT_LIMIT_MODES:
                self._check_software_limits()
        elif mode in _VELOCITY_MODES:
            self._velocity_step(mode, measured_rad_s)
        else:  # current mode: 0x2030 is read by the current loop itself
            self._regulator = _CURRENT
            self.position_demand_rad = position_rad
            self.velocity_demand_rad_s = 0.0
            self.following_error_rad = 0.0

    def _start_mode(self, mode: OperationMode, position_rad: float, measured_rad_s: float) -> None:
        """Entering Operation Enabled, or a new 0x6060: the mode starts from the present state.

        EPOS2-UNCONFIRMED: a mode written while Operation Enabled takes over at the next 1 kHz sample
        from the present position (and, for profile velocity, speed); the regulator it needs starts with
        its integrator at the current being held, so the current does not jump.
        """
        self._running_mode = mode
        self._following_error_latched = False
        self.position_demand_rad = position_rad
        self.velocity_demand_rad_s = 0.0
        self.acceleration_demand_rad_s2 = 0.0
        # EPOS2-UNCONFIRMED: a mode started with the shaft outside 0x607D may move back in: the software
        # limit error is raised only when the demand or the actual position goes from inside to outside.
        self._soft_limit_latched = self._outside_software_limits(position_rad, position_rad)
        if mode is _MODE_PROFILE_POSITION:
            self.profile_position.reset(position_rad)
        elif mode is _MODE_HOMING:
            self.homing.reset(position_rad)
        elif mode is _MODE_INTERPOLATED_POSITION:
            self.interpolated_position.reset(position_rad)
        elif mode is _MODE_PROFILE_VELOCITY:
            # EPOS2-UNCONFIRMED: the velocity profile starts from the measured speed.
            self.profile_velocity.reset(measured_rad_s)
        elif mode is _MODE_POSITION:
            self.position_demand_rad = int(self.store.stored(ODIndex.POSITION_MODE_SETTING_VALUE)) * self._rad_per_qc
        elif mode is _MODE_VELOCITY:
            self.velocity_demand_rad_s = self._velocity_set_value_rad_s()

    def _acceleration_rad_s2(self, index: ODIndex) -> float:
        # EPOS2-UNCONFIRMED: an acceleration of 0 rpm/s is taken as 1 rpm/s rather than refused.
        return rpm_per_s_to_rad_s2(max(1, int(self.store.stored(index))))

    def _profile_shape(self) -> ProfileShape:
        # 0x6086 is validated on write; a value loaded from storage outside 0/1 is taken as linear.
        value = int(self.store.stored(ODIndex.MOTION_PROFILE_TYPE))
        return ProfileShape.SINUSOIDAL if value == ProfileShape.SINUSOIDAL else ProfileShape.TRAPEZOIDAL

    def _max_speed_rpm(self) -> int:
        return int(self.store.stored(ODIndex.MOTOR_DATA, MotorDataSub.MAX_MOTOR_SPEED))

    def _velocity_set_value_rad_s(self) -> float:
        # EPOS2-UNCONFIRMED: the velocity mode set value 0x206B is limited to 0x6410:04 (maximal motor speed).
        limit = self._max_speed_rpm()
        return rpm_to_rad_s(max(-limit, min(limit, int(self.store.stored(ODIndex.VELOCITY_MODE_SETTING_VALUE)))))

    def _position_step(self, mode: OperationMode, position_rad: float, count: int, inputs: int) -> None:
        store = self.store
        rad_per_qc = self._rad_per_qc
        if mode is _MODE_HOMING:
            demand, velocity, acceleration, position_rad = self._homing_step(position_rad, count, inputs)
        elif mode is _MODE_INTERPOLATED_POSITION:
            demand, velocity, acceleration = self._ipm_step()
        elif mode is _MODE_PROFILE_POSITION:
            window_qc = int(store.stored(ODIndex.POSITION_WINDOW))
            limit_rpm = min(int(store.stored(ODIndex.PROFILE_VELOCITY)), int(store.stored(ODIndex.MAX_PROFILE_VELOCITY)))
            # EPOS2-UNCONFIRMED: a profile velocity of 0 rpm is taken as 1 rpm rather than refused.
            params = PositionProfileParameters(
                velocity=rpm_to_rad_s(max(1, limit_rpm)),
                acceleration=self._acceleration_rad_s2(ODIndex.PROFILE_ACCELERATION),
                deceleration=self._acceleration_rad_s2(ODIndex.PROFILE_DECELERATION),
                shape=self._profile_shape(),
                window=None if window_qc == _UINT32_OFF else window_qc * rad_per_qc,
                window_time_ms=int(store.stored(ODIndex.POSITION_WINDOW_TIME)),
            )
            ppm = self.profile_position
            target_qc = int(store.stored(ODIndex.TARGET_POSITION))
            ppm.step(self.state_machine.controlword, target_qc, position_rad, params, rad_per_qc)
            demand, velocity, acceleration = ppm.demand_position, ppm.demand_velocity, ppm.demand_acceleration
        else:
            # Position mode: the set value is the demand; its differences feed the feed-forward.
            # EPOS2-UNCONFIRMED: no profile and no filtering of 0x2062; velocity and acceleration
            # demands are its first and second differences over 1 ms.
            demand = int(store.stored(ODIndex.POSITION_MODE_SETTING_VALUE)) * rad_per_qc
            velocity = (demand - self.position_demand_rad) / _SLOW_TICK_S
            acceleration = (velocity - self.velocity_demand_rad_s) / _SLOW_TICK_S
        self.position_demand_rad = demand
        self.velocity_demand_rad_s = velocity
        self.acceleration_demand_rad_s2 = acceleration
        self.following_error_rad = error_rad = demand - position_rad
        self._use_regulator(_POSITION)
        self.regulator_demand_a = self.position_controller.update(
            demand, position_rad, velocity, acceleration, self._regulator_limit_a()
        )
        # EPOS2-UNCONFIRMED: the following error is checked in position mode (-1) too, and statusword
        # bit 13 stays set from the error until the fault is reset (or the mode restarts).
        max_error_qc = int(store.stored(ODIndex.MAX_FOLLOWING_ERROR))
        if max_error_qc != _UINT32_OFF and abs(error_rad) > max_error_qc * rad_per_qc:
            if not self._following_error_latched:
                self._following_error_latched = True
                self.report_error(_FOLLOWING_ERROR)

    def _homing_step(self, position_rad: float, count: int, inputs: int) -> tuple[float, float, float, float]:
        """Homing at one sample: the demand, and the actual position (redefined when homing ends)."""
        store = self.store
        rad_per_qc = self._rad_per_qc
        index_rad: float | None = None
        previous = self._previous_count
        if previous is not None:
            cpt = self.encoder.counts_per_turn
            turn_before, turn_now = previous // cpt, count // cpt
            if turn_before != turn_now:
                # EPOS2-UNCONFIRMED: the index pulse sits at every whole turn of the raw encoder count
                # (motor angle 0 at power-on), and the counter latches its exact position.
                index_rad = (max(turn_before, turn_now) * cpt - self._position_offset_qc) * rad_per_qc
        speeds = ODIndex.HOMING_SPEEDS
        params = HomingParameters(
            method=int(store.stored(ODIndex.HOMING_METHOD)),
            fast_rad_s=rpm_to_rad_s(int(store.stored(speeds, 1))),
            slow_rad_s=rpm_to_rad_s(int(store.stored(speeds, 2))),
            acceleration_rad_s2=self._acceleration_rad_s2(ODIndex.HOMING_ACCELERATION),
            offset_rad=int(store.stored(ODIndex.HOME_OFFSET)) * rad_per_qc,
            current_threshold_a=ma_to_a(int(store.stored(ODIndex.CURRENT_THRESHOLD_FOR_HOMING_MODE))),
        )
        homing = self.homing
        homing.step(self.state_machine.controlword, position_rad, inputs, index_rad, self.regulator_demand_a, params)
        if homing.reset_regulator:
            # EPOS2-UNCONFIRMED: once the hard stop is found the position PID restarts from 0 A, so the
            # integral wound up against the stop does not push the shaft off the home position.
            self.position_controller.reset(0.0)
        reached = homing.home_reached_rad
        if reached is not None:
            # The point reached becomes the home position 0x2081: shift the frame of 0x6064 by whole counts.
            delta_qc = int(store.stored(ODIndex.HOME_POSITION)) - round_half_away(reached / rad_per_qc)
            self._position_offset_qc -= delta_qc
            delta_rad = delta_qc * rad_per_qc
            homing.shift(delta_rad)
            position_rad += delta_rad
            self.position_actual_rad = position_rad
            self.position_demand_rad += delta_rad
            self.position_referenced = True
        return homing.demand_position, homing.demand_velocity, homing.demand_acceleration, position_rad

    def _ipm_step(self) -> tuple[float, float, float]:
        store = self.store
        max_acceleration = int(store.stored(ODIndex.MAX_ACCELERATION))
        limits = IpmLimits(
            warning_velocity=rpm_to_rad_s(int(store.stored(ODIndex.PROFILE_VELOCITY))),
            max_velocity=rpm_to_rad_s(int(store.stored(ODIndex.MAX_PROFILE_VELOCITY))),
            warning_acceleration=rpm_per_s_to_rad_s2(int(store.stored(ODIndex.PROFILE_ACCELERATION))),
            max_acceleration=math.inf if max_acceleration == _UINT32_OFF else rpm_per_s_to_rad_s2(max_acceleration),
            deceleration=self._acceleration_rad_s2(ODIndex.PROFILE_DECELERATION),
            underflow_warning=int(store.stored(ODIndex.INTERPOLATION_BUFFER, 2)),
            overflow_warning=int(store.stored(ODIndex.INTERPOLATION_BUFFER, 3)),
        )
        ipm = self.interpolated_position
        if ipm.step(self.state_machine.controlword, limits):
            self.report_error(_IPM_ERROR)
        return ipm.demand_position, ipm.demand_velocity, ipm.demand_acceleration

    def _outside_software_limits(self, demand_rad: float, actual_rad: float) -> bool:
        store = self.store
        index = ODIndex.SOFTWARE_POSITION_LIMIT
        low = int(store.stored(index, 1))
        high = int(store.stored(index, 2))
        rad_per_qc = self._rad_per_qc
        if low != _INT32_MIN:
            limit = low * rad_per_qc
            if demand_rad < limit or actual_rad < limit:
                return True
        if high != _INT32_MAX:
            limit = high * rad_per_qc
            if demand_rad > limit or actual_rad > limit:
                return True
        return False

    def _check_software_limits(self) -> None:
        """0x607D in the position modes: EMCY 0xFF09 (quick stop) when the demand or actual position leaves it."""
        outside = self._outside_software_limits(self.position_demand_rad, self.position_actual_rad)
        if outside and not self._soft_limit_latched:
            self._soft_limit_latched = True
            self.report_error(_SOFTWARE_LIMIT_ERROR)
        elif not outside:
            self._soft_limit_latched = False

    def _check_limit_switches(self, inputs: int, mode: OperationMode) -> None:
        """A limit switch that becomes active in Operation Enabled: EMCY 0xFF06 / 0xFF07 (quick stop).

        Homing uses the limit switches as references and raises no error.
        EPOS2-UNCONFIRMED: only a switch that becomes active raises the error, so after the fault reset
        the host can move the shaft off a switch it is standing on.
        """
        active = inputs & (NEGATIVE_LIMIT_BIT | POSITIVE_LIMIT_BIT)
        rising = active & ~self._limit_switch_latched
        self._limit_switch_latched = active
        if mode is _MODE_HOMING:
            return
        if rising & NEGATIVE_LIMIT_BIT:
            self.report_error(_NEGATIVE_LIMIT_ERROR)
        elif rising & POSITIVE_LIMIT_BIT:
            self.report_error(_POSITIVE_LIMIT_ERROR)

    def _supply_code(self) -> int | None:
        """The EMCY code of the supply now: 0x3220 below the window, 0x3210 above it, None inside."""
        voltage = self.power_stage.supply_voltage_v
        config = self.config
        if voltage < config.undervoltage_v:
            return _UNDER_VOLTAGE
        if voltage > config.overvoltage_v:
            return _OVER_VOLTAGE
        return None

    def _check_supply(self) -> None:
        """Supply window at 1 kHz: EMCY 0x3220 / 0x3210 once when the supply leaves it; held while outside."""
        code = self._supply_code()
        if code != self._supply_error:
            self._supply_error = code
            if code is not None:
                self.report_error(code)

    def _end_stops(self) -> None:
        """The free shaft's mechanical end stops: it cannot pass them and stops dead there."""
        stops = self._stops_rad
        assert stops is not None
        motor = self.motor
        if motor.angle_rad < stops[0]:
            motor.angle_rad = stops[0]
            motor.omega_rad_s = max(0.0, motor.omega_rad_s)
        elif motor.angle_rad > stops[1]:
            motor.angle_rad = stops[1]
            motor.omega_rad_s = min(0.0, motor.omega_rad_s)

    def _velocity_step(self, mode: OperationMode, measured_rad_s: float) -> None:
        store = self.store
        if mode is _MODE_PROFILE_VELOCITY:
            limit_rpm = min(int(store.stored(ODIndex.MAX_PROFILE_VELOCITY)), self._max_speed_rpm())
            target_rpm = max(-limit_rpm, min(limit_rpm, int(store.stored(ODIndex.TARGET_VELOCITY))))
            actual_rpm = self.velocity_meter.rpm
            window_rpm = int(store.stored(ODIndex.VELOCITY_WINDOW))
            pvm = self.profile_velocity
            pvm.step(
                self.state_machine.controlword,
                rpm_to_rad_s(target_rpm),
                self._acceleration_rad_s2(ODIndex.PROFILE_ACCELERATION),
                self._acceleration_rad_s2(ODIndex.PROFILE_DECELERATION),
                self._profile_shape(),
                in_window=abs(target_rpm - actual_rpm) <= window_rpm,
                in_window_halted=abs(actual_rpm) <= window_rpm,
                window_time_ms=int(store.stored(ODIndex.VELOCITY_WINDOW_TIME)),
                speed_zero=actual_rpm == 0,
            )
            demand, acceleration = pvm.demand_velocity, pvm.demand_acceleration
        else:
            # EPOS2-UNCONFIRMED: velocity mode uses 0x206B as it is (no ramp); the acceleration
            # feed-forward sees its difference over 1 ms.
            demand = self._velocity_set_value_rad_s()
            acceleration = (demand - self.velocity_demand_rad_s) / _SLOW_TICK_S
        self.velocity_demand_rad_s = demand
        self.acceleration_demand_rad_s2 = acceleration
        self.position_demand_rad = self.position_actual_rad
        self.following_error_rad = 0.0
        self._use_regulator(_VELOCITY)
        self.regulator_demand_a = self.velocity_controller.update(
            demand, measured_rad_s, acceleration, self._regulator_limit_a()
        )

    def _track_quick_stop(self) -> None:
        """Start the quick-stop ramp when Quick Stop Active / Fault Reaction Active (enabled) is entered.

        The ramp starts from the speed measured last and decelerates linearly with 0x6085 (read
        then); its first sample is the next 1 kHz sample. The velocity PI, started bumplessly at
        the current being held, follows it in every mode (`_quick_stop_step`). When the ramp
        reaches 0 the state machine is told: Quick Stop Active then holds speed 0 on the velocity
        loop, the fault reaction ends in Fault. A drive at rest has nothing to ramp: the ramp has
        ended at once.

        EPOS2-UNCONFIRMED: the EPOS2 ramps in every mode, current mode included, through its speed
        regulator; the ramp is linear whatever 0x6086 says, starts from the measured speed, and has
        ended once its demand is 0 and the measured speed 0x606C reads 0 (so a drive that cannot
        follow the ramp, at its current limit, keeps braking before the fault reaction cuts power).
        """
        if self.state_machine.state not in _RAMP_STATES:
            self._quick_stop_ramp = None
            self._quick_stop_ramp_done = False
            return
        if self._quick_stop_ramp is not None:
            return
        measured_rad_s = self.velocity_meter.qc_per_s * self._rad_per_qc
        ramp = Trajectory.stop(
            0.0, measured_rad_s, self._acceleration_rad_s2(ODIndex.QUICKSTOP_DECELERATION), ProfileShape.TRAPEZOIDAL
        )
        self._quick_stop_ramp = ramp
        self._quick_stop_start = self._slow_sample + 1
        self._quick_stop_ramp_done = ramp.finished(0.0) and self.velocity_meter.qc_per_s == 0
        self._running_mode = None
        self._use_regulator(_VELOCITY)

    def _quick_stop_step(self, position_rad: float, measured_rad_s: float) -> None:
        """Quick Stop Active / Fault Reaction Active (enabled): follow the ramp of `_track_quick_stop`."""
        ramp = self._quick_stop_ramp
        if ramp is None:  # the state changed after the tick's state-machine step (a fault in this tick)
            self._track_quick_stop()
            ramp = self._quick_stop_ramp
            assert ramp is not None
            self._quick_stop_start = self._slow_sample
        t_s = (self._slow_sample - self._quick_stop_start) * _SLOW_TICK_S
        _, velocity, acceleration = ramp.sample(t_s)
        self._quick_stop_ramp_done = ramp.finished(t_s) and self.velocity_meter.qc_per_s == 0
        self.velocity_demand_rad_s = velocity
        self.acceleration_demand_rad_s2 = acceleration
        self.position_demand_rad = position_rad
        self.following_error_rad = 0.0
        self.regulator_demand_a = self.velocity_controller.update(
            velocity, measured_rad_s, acceleration, self._regulator_limit_a()
        )

    def _regulator_limit_a(self) -> float:
        """Output limit of the 1 kHz regulators: the current limit of the last tick (0x6410:02, or I2t)."""
        limit = self._current_limit_a
        if limit > 0.0:
            return limit
        return ma_to_a(int(self.store.stored(ODIndex.MOTOR_DATA, MotorDataSub.OUTPUT_CURRENT_LIMIT)))
