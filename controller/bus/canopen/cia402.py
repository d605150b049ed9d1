"""The CiA 402 drive profile: power state machine, controlword and statusword, modes, and
the units of cyclic synchronous torque (CST) on a linear axis.

Both ends use it: the emulated drive steps `transition` (the device's finite state
automaton, CiA 402 / IEC 61800-7-201 figure "state machine"), the master reads
`state_of(statusword)` and sends `walk_command(state)` until OPERATION ENABLED.

Statusword (0x6041) per state, mask / value:

    NOT READY TO SWITCH ON  0x4F / 0x00    QUICK STOP ACTIVE      0x6F / 0x07
    SWITCH ON DISABLED      0x4F / 0x40    FAULT REACTION ACTIVE  0x4F / 0x0F
    READY TO SWITCH ON      0x6F / 0x21    FAULT                  0x4F / 0x08
    SWITCHED ON             0x6F / 0x23
    OPERATION ENABLED       0x6F / 0x27

Controlword (0x6040) commands (bits 7, 3, 2, 1, 0; x: ignored): shutdown 0xxx x110 (0x06),
switch on 0xxx 0111 (0x07), enable operation 0xxx 1111 (0x0F), disable operation 0xxx 0111
(0x07), disable voltage 0xxx xx0x (0x00), quick stop 0xxx x01x (0x02), fault reset: the
rising edge of bit 7.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

#: Modes of operation (0x6060 / 0x6061): cyclic synchronous torque.
MODE_CST = 10
#: 0x6502 "supported drive modes": bit (mode - 1) for the modes 1..10; CST is bit 9.
SUPPORTED_CST = 1 << (MODE_CST - 1)
#: 0x1000 device type of a CiA 402 servo drive (profile 402 = 0x192, type 0x02 servo).
DEVICE_TYPE_SERVO = 0x0002_0192


class State(enum.Enum):
    """The power drive system's states (statusword mask, value)."""

    NOT_READY_TO_SWITCH_ON = (0x4F, 0x00)
    SWITCH_ON_DISABLED = (0x4F, 0x40)
    READY_TO_SWITCH_ON = (0x6F, 0x21)
    SWITCHED_ON = (0x6F, 0x23)
    OPERATION_ENABLED = (0x6F, 0x27)
    QUICK_STOP_ACTIVE = (0x6F, 0x07)
    FAULT_REACTION_ACTIVE = (0x4F, 0x0F)
    FAULT = (0x4F, 0x08)

    @property
    def label(self) -> str:
        return self.name.replace("_", " ")


class Sw(enum.IntFlag):
    """Statusword bits."""

    READY_TO_SWITCH_ON = 1 << 0
    SWITCHED_ON = 1 << 1
    OPERATION_ENABLED = 1 << 2
    FAULT = 1 << 3
    VOLTAGE_ENABLED = 1 << 4
    QUICK_STOP = 1 << 5  # active low: 0 while quick stop is active
    SWITCH_ON_DISABLED = 1 << 6
    WARNING = 1 << 7
    REMOTE = 1 << 9  # the controlword is processed (over the bus)
    TARGET_REACHED = 1 << 10
    INTERNAL_LIMIT = 1 << 11
    FOLLOWS_TARGET = 1 << 12  # CST: the drive follows the target torque


class Command(enum.Enum):
    """Controlword commands (the value the master writes)."""

    SHUTDOWN = 0x06
    SWITCH_ON = 0x07  # also "disable operation" from OPERATION ENABLED
    ENABLE_OPERATION = 0x0F
    DISABLE_VOLTAGE = 0x00
    QUICK_STOP = 0x02
    FAULT_RESET = 0x80

    @property
    def word(self) -> int:
        return self.value


DISABLE_OPERATION = Command.SWITCH_ON
CW_FAULT_RESET_BIT = 0x80


def state_of(statusword: int) -> State | None:
    """The state a statusword reports (None: no state matches, a malformed word)."""
    for state in State:
        mask, value = state.value
        if statusword & mask == value:
            return state
    return None


def statusword_of(state: State, *, warning: bool = False, internal_limit: bool = False,
                  follows_target: bool = False) -> int:
    """The statusword a drive sends in `state`: the state's bits, voltage enabled where
    power is on, quick stop (bit 5, active low) except in QUICK STOP ACTIVE, remote."""
    word = state.value[1] | Sw.REMOTE
    if state in (State.READY_TO_SWITCH_ON, State.SWITCHED_ON, State.OPERATION_ENABLED,
                 State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE):
        word |= Sw.VOLTAGE_ENABLED
    if warning:
        word |= Sw.WARNING
    if internal_limit:
        word |= Sw.INTERNAL_LIMIT
    if follows_target and state is State.OPERATION_ENABLED:
        word |= Sw.FOLLOWS_TARGET
    return int(word)


def command_of(controlword: int) -> Command | None:
    """The command a controlword carries, by CiA 402's bit patterns (bit 7 set: fault
    reset, acted on only at its rising edge). None: no command (e.g. 0x01, 0x0B)."""
    if controlword & CW_FAULT_RESET_BIT:
        return Command.FAULT_RESET
    low = controlword & 0x0F
    if not low & 0x02:
        return Command.DISABLE_VOLTAGE  # xx0x
    if not low & 0x04:
        return Command.QUICK_STOP  # x01x
    if low & 0x07 == 0x06:
        return Command.SHUTDOWN  # x110
    if low == 0x07:
        return Command.SWITCH_ON  # 0111 (disable operation in OPERATION ENABLED)
    if low == 0x0F:
        return Command.ENABLE_OPERATION  # 1111
    return None


#: Quick stop option codes (0x605A) this profile supports: 0 disable the drive function
#: (torque off at once), 1 / 2 stop on the deceleration ramp then SWITCH ON DISABLED,
#: 5 / 6 stop on the ramp and stay in QUICK STOP ACTIVE. (3, 4: current / voltage limit
#: stops, not supported.) The emulator has one deceleration, 0x6085, for 1, 2, 5 and 6.
QUICK_STOP_OPTIONS = frozenset({0, 1, 2, 5, 6})
#: Fault reaction option codes (0x605E): 0 torque off, 1 / 2 stop on the ramp.
FAULT_REACTION_OPTIONS = frozenset({0, 1, 2})


#: The commanded transitions of the device FSA (CiA 402 numbers), besides disable voltage
#: (to SWITCH ON DISABLED from every powered state) and 16 (quick stop option 5..8).
_TRANSITIONS: dict[tuple[State, Command], State] = {
    (State.SWITCH_ON_DISABLED, Command.SHUTDOWN): State.READY_TO_SWITCH_ON,  # 2
    (State.READY_TO_SWITCH_ON, Command.QUICK_STOP): State.SWITCH_ON_DISABLED,  # 7
    (State.READY_TO_SWITCH_ON, Command.SWITCH_ON): State.SWITCHED_ON,  # 3
    (State.READY_TO_SWITCH_ON, Command.ENABLE_OPERATION): State.OPERATION_ENABLED,  # 3 + 4
    (State.SWITCHED_ON, Command.QUICK_STOP): State.SWITCH_ON_DISABLED,  # 10
    (State.SWITCHED_ON, Command.SHUTDOWN): State.READY_TO_SWITCH_ON,  # 6
    (State.SWITCHED_ON, Command.ENABLE_OPERATION): State.OPERATION_ENABLED,  # 4
    (State.OPERATION_ENABLED, Command.QUICK_STOP): State.QUICK_STOP_ACTIVE,  # 11
    (State.OPERATION_ENABLED, Command.SHUTDOWN): State.READY_TO_SWITCH_ON,  # 8
    (State.OPERATION_ENABLED, Command.SWITCH_ON): State.SWITCHED_ON,  # 5
}


def transition(state: State, controlword: int, previous_controlword: int,
               quick_stop_option: int = 2) -> State:
    """The device's next state after receiving `controlword` (previous: the one before,
    for the fault reset edge). Automatic transitions (0, 1, 12 after the stop, 14) are
    the drive's, not a command's; a command with no transition from `state` is ignored."""
    cmd = command_of(controlword)
    if state is State.FAULT:
        rising = controlword & CW_FAULT_RESET_BIT and not previous_controlword & \
            CW_FAULT_RESET_BIT
        return State.SWITCH_ON_DISABLED if rising else state  # 15
    if state in (State.NOT_READY_TO_SWITCH_ON, State.FAULT_REACTION_ACTIVE) or cmd is None \
            or cmd is Command.FAULT_RESET:
        return state
    if cmd is Command.DISABLE_VOLTAGE:
        return State.SWITCH_ON_DISABLED  # 7, 9, 10, 12
    if state is State.QUICK_STOP_ACTIVE and cmd is Command.ENABLE_OPERATION:
        return State.OPERATION_ENABLED if quick_stop_option in (5, 6) else state  # 16
    return _TRANSITIONS.get((state, cmd), state)


#: The controlword that moves a drive from each state one step towards OPERATION ENABLED
#: (the master's walk; FAULT needs a fault reset, FAULT REACTION ACTIVE and NOT READY
#: TO SWITCH ON end by themselves).
_WALK = {
    State.SWITCH_ON_DISABLED: Command.SHUTDOWN,
    State.READY_TO_SWITCH_ON: Command.SWITCH_ON,
    State.SWITCHED_ON: Command.ENABLE_OPERATION,
    State.OPERATION_ENABLED: Command.ENABLE_OPERATION,
    State.QUICK_STOP_ACTIVE: Command.DISABLE_VOLTAGE,
    State.FAULT: Command.FAULT_RESET,
}


def walk_command(state: State) -> Command | None:
    """The master's next command towards OPERATION ENABLED from `state` (None: wait)."""
    return _WALK.get(state)


#: CiA 301 / 402 emergency error codes the drive reports (0x603F, EMCY), with their text.
ERROR_CODES: dict[int, str] = {
    0x0000: "no error / error reset",
    0x1000: "generic error",
    0x5530: "data storage (non-volatile memory) error",
    0x6010: "software reset (watchdog)",
    0x8100: "communication (generic): NMT left operational while enabled",
    0x8130: "life guard or heartbeat error",
    0x8210: "PDO not processed due to length error",
    0x8220: "PDO length exceeded",
    0x8250: "RPDO timeout",
    0x8700: "SYNC controller error (SYNC lost)",
    0xFF00: "manufacturer specific",
}
ERR_COMMUNICATION, ERR_HEARTBEAT, ERR_PDO_LENGTH = 0x8100, 0x8130, 0x8210
ERR_RPDO_TIMEOUT, ERR_SYNC_LOST = 0x8250, 0x8700


def error_text(code: int) -> str:
    """The error code's meaning (its class for an unlisted code)."""
    if code in ERROR_CODES:
        return ERROR_CODES[code]
    return f"error class 0x{code >> 8:02X}xx"


def interpolation_period(seconds: float) -> tuple[int, int]:
    """0x60C2 (value, index) for a period: value * 10**index s, value in 1..255 and index
    in -6..0, the coarsest exact one (1 ms -> (1, -3); 40 ms -> (40, -3))."""
    for index in range(0, -7, -1):
        value = seconds / 10.0 ** index
        if abs(value - round(value)) < 1e-9 * max(1.0, value) and 1 <= round(value) <= 255:
            return round(value), index
    raise ValueError(f"period {seconds!r} s has no 0x60C2 form value * 10**index s with "
                     "value in 1..255 and index in -6..0")


def period_of(value: int, index: int) -> float:
    """Seconds of a 0x60C2 (value, index) pair."""
    return value * 10.0 ** index


INT16_MAX, INT32_MAX = 2**15 - 1, 2**31 - 1


def _round_half_away(x: float) -> int:
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


@dataclass(frozen=True)
class AxisScaling:
    """The drive's units for a linear axis.

    increments_per_m (0x2000): position 0x6064 in increments, velocity 0x606C in
    increments per second. rated_torque_mnm (0x6076): the unit of 0x6071 / 0x6077 is one
    per mille of it. force_per_torque (0x2001): newtons per newton metre (a pinion of
    radius r gives 1 / r). max_torque_permille (0x6072): the drive's torque limit.
    """

    increments_per_m: int = 10_000_000
    rated_torque_mnm: int = 100
    force_per_torque: float = 100.0
    max_torque_permille: int = 5000

    def __post_init__(self) -> None:
        if not (isinstance(self.increments_per_m, int) and 1 <= self.increments_per_m
                <= INT32_MAX):
            raise ValueError(f"increments per metre must be an integer in 1..{INT32_MAX}, "
                             f"got {self.increments_per_m!r}")
        if not (isinstance(self.rated_torque_mnm, int) and 1 <= self.rated_torque_mnm
                < 2**32):
            raise ValueError(f"rated torque must be an integer number of mN m >= 1, got "
                             f"{self.rated_torque_mnm!r}")
        if not (math.isfinite(self.force_per_torque) and self.force_per_torque > 0):
            raise ValueError(f"force per unit torque must be finite and > 0 N/(N m), got "
                             f"{self.force_per_torque!r}")
        if not (isinstance(self.max_torque_permille, int)
                and 1 <= self.max_torque_permille <= INT16_MAX):
            raise ValueError(f"max torque must be an integer per mille in 1..{INT16_MAX}, "
                             f"got {self.max_torque_permille!r}")

    @property
    def newton_per_permille(self) -> float:
        """The force of one unit of 0x6071 / 0x6077 [N]."""
        return self.rated_torque_mnm * self.force_per_torque / 1e6

    @property
    def max_force_n(self) -> float:
        """The force at the drive's torque limit 0x6072 [N]."""
        return self.max_torque_permille * self.newton_per_permille

    @property
    def metres_per_increment(self) -> float:
        return 1.0 / self.increments_per_m

    def increments(self, metres: float) -> int:
        """Position (or velocity per second) in increments, rounded, saturated to int32."""
        if not math.isfinite(metres):
            raise ValueError(f"position {metres!r} is not finite")
        return max(-INT32_MAX - 1, min(INT32_MAX, _round_half_away(metres
                                                                   * self.increments_per_m)))

    def metres(self, increments: int) -> float:
        """Increments (per second) in metres (per second)."""
        return increments / self.increments_per_m

    def torque_permille(self, force_n: float) -> int:
        """A force command as target torque (0x6071): rounded half away from zero, limited
        to +-max torque (0x6072)."""
        if math.isnan(force_n):
            raise ValueError("force is NaN")
        lim = self.max_torque_permille
        if math.isinf(force_n):
            return lim if force_n > 0 else -lim
        return max(-lim, min(lim, _round_half_away(force_n / self.newton_per_permille)))

    def force_n(self, permille: int) -> float:
        """A torque value (0x6071 / 0x6077) as force [N]."""
        return permille * self.newton_per_permille
