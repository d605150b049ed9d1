"""The plant emulator as a CiA 402 servo drive in cyclic synchronous torque (CST): NMT,
SDO (the canopen library's LocalNode), PDOs, the power state machine, the stop ramps, the
faults and the SYNC-driven plant cycle. Independent of the bus loop (`node`): feed
it frames and instants, it sends its frames through a callable and returns record rows.

The cycle, on each SYNC k (CiA 301 synchronous PDOs, one period of delay):

1. if the plant clock runs, advance the plant over [t_k-1, t_k) with the force decided at
   SYNC k-1 (`Plant.advance`, t pinned to k dt as `plant_emulator.drives.own` does);
2. apply the RPDO data received since SYNC k-1 (controlword -> `cia402.transition`,
   target torque 0x6071 latched);
3. supervision: a stop ramp that has ended (|v| <= 0x2004), RPDO timeout (0x2002 SYNCs
   without an RPDO in OPERATION ENABLED);
4. the force over [t_k, t_k+1): the target torque limited to +-0x6072 in OPERATION
   ENABLED, the brake -m v / dt limited to +-m 0x6085 and +-0x6072 in a stop ramp (quick
   stop 1 / 2 / 5 / 6, fault reaction 1 / 2), else 0; quantised to per mille of 0x6076;
5. sample x, v at t_k and send the TPDOs due (NMT OPERATIONAL only);
6. return the record row.

The plant clock starts (tick 0, t = 0) at the first SYNC whose step 2 leaves the drive in
OPERATION ENABLED, with dt = 0x60C2 at that moment, and then advances one dt per SYNC in
every state. So a master that answers TPDO(k) with u_k before SYNC k+1 gets the force
u_k-1 over [t_k, t_k+1) (and the target latched before tick 0 over [t_0, t_1)).

Faults (EMCY with the CiA code and 0x1001, 0x603F, 0x1003, FAULT REACTION ACTIVE, the
reaction per 0x605E for at least one period, then FAULT at standstill): RPDO timeout
0x8250, SYNC lost 0x8700, heartbeat of the master lost 0x8130, RPDO length 0x8210, NMT
OPERATIONAL left while enabled 0x8100. Fault reset: the rising edge of controlword bit 7
(or SIGUSR1, a reset input), accepted once the cause is gone (SYNC and heartbeat seen
again), with EMCY 0x0000.

Choices where the profile leaves room: SDO writes of 0x6040 / 0x6071 act at once (like
an RPDO of type 254); 0x6060 != 10 when enabling keeps the drive in SWITCHED ON with the
statusword's warning bit 7 set; quick stop option 0 goes straight to SWITCH ON DISABLED;
RESET NODE is a restart (torque off at once, no fault); EMCY is sent in PRE-OPERATIONAL
and OPERATIONAL, and the 0x8100 EMCY before the NMT state changes.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from operator import attrgetter
from pathlib import Path
from typing import Any, Protocol

from canopen.sdo import SdoAbortedError

from controller.bus.canopen import cia402, cob, eds
from controller.bus.canopen.cia402 import State
from controller.bus.canopen.cob import NmtCommand, NmtState
from controller.bus.canopen.pdo import PdoError
from controller.bus.own.frames import Mode
from controller.runtime.timing import LOCKSTEP_WINDOW_S, RunMode, now_ns
from plant_emulator.drives.cia402.objects import PdoChannel
from plant_emulator.drives.cia402.slave import CanopenSlave, Send
from plant_emulator.drives.own import RECORD_COLUMNS as OWN_COLUMNS
from plant_emulator.plant.params import PlantParams
from plant_emulator.plant.stepper import Plant, PlantState

#: The record's columns: those of `plant_emulator.drives.own.RECORD_COLUMNS`, then statusword,
#: target torque (per mille) and the SYNC counter (0: none; -1: the drive's own timer).
RECORD_COLUMNS = (*OWN_COLUMNS, "statusword", "target_permille", "sync_counter")

FAULT_REASONS = {cia402.ERR_RPDO_TIMEOUT: "rpdo_timeout", cia402.ERR_SYNC_LOST: "sync_lost",
                 cia402.ERR_HEARTBEAT: "heartbeat_lost", cia402.ERR_PDO_LENGTH: "pdo_length",
                 cia402.ERR_COMMUNICATION: "nmt_left_operational"}
RAMPS = (State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE)
POWERED = (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)
#: TPDO objects the drive holds as attributes (sampled at the SYNC, or live).
SAMPLED = {(eds.STATUSWORD, 0): "statusword", (eds.POSITION_ACTUAL, 0): "pos",
           (eds.VELOCITY_ACTUAL, 0): "vel", (eds.TORQUE_ACTUAL, 0): "torque",
           (eds.TARGET_TORQUE, 0): "target", (eds.CONTROLWORD, 0): "controlword",
           (eds.ERROR_CODE, 0): "error_code", (eds.ERROR_REGISTER, 0): "error_register"}
#: statusword_of per (state, warning, internal limit), computed once (enum flags are slow).
STATUSWORDS = {(s, w, i): cia402.statusword_of(s, warning=w, internal_limit=i,
                                               follows_target=True)
               for s in State for w in (False, True) for i in (False, True)}
MODE_OF = {State.OPERATION_ENABLED: Mode.RUN, State.QUICK_STOP_ACTIVE: Mode.SAFE_STOP,
           State.FAULT_REACTION_ACTIVE: Mode.FAULT, State.FAULT: Mode.FAULT}


class AxisPlant(Protocol):
    """The axis the drive turns its torque into motion on: `plant_emulator.plant.stepper
    .Plant` (the thesis' friction, compiled ROS3P), or any other with its interface (the
    unit tests inject a frictionless mass, so the CiA 402 logic is tested without the
    physics). `params.m` is the mass the stop ramp brakes."""

    @property
    def params(self) -> PlantParams: ...

    def advance(self, state: PlantState, force: float, dt: float) -> PlantState:
        """The state after `dt` s with `force` [N] held (zero-order hold)."""

    def friction(self, state: PlantState) -> float:
        """The friction force [N] at `state` (the record's F)."""


@dataclass(frozen=True)
class Cia402Config:
    """Everything the emulated drive needs besides its bus."""

    node_id: int
    eds: Path | None = None  # None: the project's EDS (`controller.bus.canopen.eds.eds_path`)
    plant: PlantParams = field(default_factory=PlantParams)
    mode: RunMode = "realtime"
    duration: float | None = None  # s of record (None: the whole session)
    lockstep_timeout: float = LOCKSTEP_WINDOW_S  # s without SYNC in lockstep: SYNC loss
    idle_exit: float = 30.0  # s without any frame before the node exits
    #: exit when the master ends the session (NMT pre-operational / stop / reset after
    #: OPERATION ENABLED): the harness's option. By default the drive stays on the bus,
    #: as a real one does (STOPPED answers heartbeats and obeys NMT start; reset node
    #: boots again with its defaults), until its idle timeout.
    session_exit: bool = False
    x0: float = 0.0  # m: where the axis stands when the drive starts

    def __post_init__(self) -> None:
        cob.check_node_id(self.node_id)
        if not math.isfinite(self.x0):
            raise ValueError(f"x0 must be a finite position [m], got {self.x0!r}")
        if self.mode not in ("realtime", "lockstep"):
            raise ValueError(f"mode must be realtime or lockstep, got {self.mode!r}")
        if self.duration is not None and not (math.isfinite(self.duration)
                                              and self.duration > 0):
            raise ValueError(f"duration must be a finite number > 0 s, got {self.duration!r}")
        for name in ("lockstep_timeout", "idle_exit"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 < value <= 3600):
                raise ValueError(f"{name} must be a number of seconds in (0, 3600], got "
                                 f"{value!r}")


@dataclass(frozen=True)
class StateEvent:
    """A CiA 402 state entered, with the tick (-1 before the plant clock) and why."""

    tick: int
    state: str
    cause: str


class Cia402Device(CanopenSlave):
    """The drive's logic on the axis `plant` (None: `Plant(cfg.plant)`). `boot()` first;
    then `on_nmt`, `on_sdo`, `on_rpdo`, `on_sync`, `on_heartbeat` per frame, `poll(now)`
    for the timers (SYNC and heartbeat loss, the own timer of a stop after a SYNC loss)."""

    def __init__(self, cfg: Cia402Config, send: Send, bus: Any = None,
                 log: logging.Logger | None = None, od: Any = None,
                 plant: AxisPlant | None = None) -> None:
        super().__init__(cfg.node_id, od if od is not None else
                         eds.load_od(cfg.eds, cfg.node_id), send, bus, log)
        self.cfg = cfg
        self.plant: AxisPlant = plant if plant is not None else Plant(cfg.plant)
        self.s = PlantState(x=cfg.x0)
        # the state machine and the commands
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.controlword = 0
        self.target = 0  # 0x6071 latched [per mille]
        self.pending: dict[int, tuple[PdoChannel, tuple[Any, ...], int]] = {}  # sync RPDOs
        self.async_arrival: int | None = None  # an RPDO 254/255 acted since the last SYNC
        self.enable_refused = False
        self.enable_refusals = 0
        # the plant clock and the cycle
        self.running = False
        self.k = -1
        self.dt = cia402.period_of(*self._interpolation())
        self.t_base, self.k_base = 0.0, 0
        self.force = 0.0
        self.torque = 0  # per mille over the coming period
        self.cmd_tick = -1
        self.ramp_cycles = 0
        self.streak = 0  # SYNCs in OPERATION ENABLED without an RPDO
        self.pos = self.vel = 0
        self.statusword = 0
        # supervision
        self.last_sync_ns: int | None = None
        self.free_running = False
        self.free_due_ns = 0
        self.free_ticks = 0
        self.causes: set[int] = set()  # fault causes still present
        self.faulted = False  # any fault reaction in this run
        self.first_fault: tuple[int, str, int | None] | None = None
        # diagnostics (0x2010) and events
        self.oe_syncs = self.norpdo_syncs = 0
        self.rejected = 0  # frames rejected by the node loop (0x2010:3), set by it
        self.ever_enabled = False
        self.session_ended = False
        self.rearm_requested = False
        self.states: list[StateEvent] = []
        self._warned: set[tuple[int, Any]] = set()
        self.live.update({
            (eds.STATUSWORD, 0): self._statusword, (eds.MODES_DISPLAY, 0): self._mode_display,
            (eds.POSITION_ACTUAL, 0): lambda: self.scaling.increments(self.s.x),
            (eds.VELOCITY_ACTUAL, 0): lambda: self.scaling.increments(self.s.v),
            (eds.TORQUE_ACTUAL, 0): lambda: self.torque,
            (eds.CONTROLWORD, 0): lambda: self.controlword,
            (eds.TARGET_TORQUE, 0): lambda: self.target,
            (eds.CYCLE_DIAGNOSTICS, 1): lambda: self.oe_syncs,
            (eds.CYCLE_DIAGNOSTICS, 2): lambda: self.norpdo_syncs,
            (eds.CYCLE_DIAGNOSTICS, 3): lambda: self.rejected,
        })
        self.configure()
        self.statusword = self._statusword()

    # ------------------------------------------------------------------ the slave's hooks

    def tick(self) -> int:
        return self.k if self.running else -1

    def enabled(self) -> bool:
        return self.state is State.OPERATION_ENABLED

    def written(self, index: int, sub: int, value: Any) -> None:
        """SDO writes of the controlword and the target act at once (as an RPDO 254)."""
        if index == eds.CONTROLWORD:
            self._apply_controlword(value, "SDO")
        elif index == eds.TARGET_TORQUE:
            self.target = value

    def configured(self) -> None:
        o = self.objects
        self.scaling = cia402.AxisScaling(
            int(o.get(eds.INCREMENTS_PER_M)), int(o.get(eds.RATED_TORQUE)),
            float(o.get(eds.FORCE_PER_TORQUE)), int(o.get(eds.MAX_TORQUE)))
        self.npp = self.scaling.newton_per_permille
        self._tpdo_values = [self._tpdo_getters(ch) for ch in self.tpdos]
        if not self.hb_ms:
            self.causes.discard(cia402.ERR_HEARTBEAT)

    def _interpolation(self) -> tuple[int, int]:
        o = self.objects
        return o.get(eds.INTERPOLATION_PERIOD, 1), o.get(eds.INTERPOLATION_PERIOD, 2)

    def _tpdo_getters(self, ch: PdoChannel) -> Callable[[], tuple[Any, ...]]:
        """The values of a TPDO: the sample of this SYNC and the drive's live values as
        attributes (one `attrgetter` call), else the object's value."""
        names = [SAMPLED.get(key) for key in ch.objects]
        if all(names):
            get = attrgetter(*names)
            return (lambda: get(self)) if len(names) > 1 else lambda: (get(self),)
        getters = [(lambda n=n: getattr(self, n)) if n else
                   self.live.get(key) or (lambda key=key: self.objects[key])
                   for n, key in zip(names, ch.objects, strict=True)]
        return lambda: tuple(g() for g in getters)

    # ------------------------------------------------------------------ NMT

    def boot(self) -> None:
        """Power on: boot-up message, PRE-OPERATIONAL, heartbeat, SWITCH ON DISABLED."""
        self.nmt_to(NmtCommand.RESET_NODE, "boot")
        self._set_state(State.SWITCH_ON_DISABLED, "boot (automatic)")

    def on_nmt(self, cmd: NmtCommand) -> None:
        """An NMT command addressed to this node (or to all)."""
        leaving = self.nmt is NmtState.OPERATIONAL and cmd is not NmtCommand.START
        if self.ever_enabled and cmd is not NmtCommand.START:
            self.session_ended = True
        self.pending.clear()
        if cmd is NmtCommand.RESET_NODE:
            if self.state in POWERED:
                self.log.warning("drive: RESET NODE while %s: torque off at once (the "
                                 "application restarts)", self.state.label)
            self.causes.clear()
            self.error_code = self.error_register = 0
            self.reset_objects()
            self._set_state(State.NOT_READY_TO_SWITCH_ON, "reset node")
            self.force, self.torque, self.target, self.controlword = 0.0, 0, 0, 0
            self.enable_refused = False
            self.nmt_to(cmd, cmd.name)
            self._set_state(State.SWITCH_ON_DISABLED, "reset node (automatic)")
            return
        if leaving and self.state is State.OPERATION_ENABLED:
            self.raise_fault(cia402.ERR_COMMUNICATION, f"NMT {cmd.name} left OPERATIONAL "
                             "while OPERATION ENABLED", force_emcy=True)
        if cmd is NmtCommand.RESET_COMMUNICATION:
            self.reset_objects(0x1000, 0x1FFF)
        self.nmt_to(cmd, cmd.name)

    # ------------------------------------------------------------------ RPDO

    def on_rpdo(self, ch: PdoChannel, data: bytes, arrival_ns: int) -> bool:
        """An RPDO frame in OPERATIONAL; False (and the fault 0x8210) if its length is
        not the mapping's."""
        try:
            values = ch.codec.decode(data)
        except PdoError as exc:
            self.raise_fault(cia402.ERR_PDO_LENGTH, str(exc))
            return False
        if ch.synchronous:
            self.pending[ch.number] = (ch, values, arrival_ns)
        else:
            self._apply_rpdo(ch, values, "RPDO")
            self.async_arrival = arrival_ns
        return True

    def _apply_rpdo(self, ch: PdoChannel, values: tuple[Any, ...], why: str) -> None:
        cw = None
        for (index, sub), value in zip(ch.objects, values, strict=True):
            if index == eds.CONTROLWORD:
                cw = value
            elif index == eds.TARGET_TORQUE:
                self.target = value
            else:
                try:
                    self.objects.check_write(index, sub, value,
                                             self.state is State.OPERATION_ENABLED)
                except SdoAbortedError as exc:
                    if (index, value) not in self._warned:
                        self._warned.add((index, value))
                        self.log.warning("drive: %s value %r for 0x%04X ignored (%s)",
                                         ch.name, value, index, exc)
                    continue
                self.objects.values[(index, sub)] = value
                if index == eds.MAX_TORQUE and value != self.scaling.max_torque_permille:
                    self.scaling = replace(self.scaling, max_torque_permille=int(value))
        if cw is not None:
            self._apply_controlword(cw, why)

    # ------------------------------------------------------------------ state machine

    def _statusword(self) -> int:
        """`cia402.statusword_of` the state; warning: an enable refused (0x6060 not CST);
        internal limit: the target beyond 0x6072."""
        return STATUSWORDS[(self.state, self.enable_refused,
                            abs(self.target) > self.scaling.max_torque_permille)]

    def _mode_display(self) -> int:
        return int(self.objects.get(eds.MODES))

    def _set_state(self, new: State, cause: str) -> None:
        if new is self.state:
            return
        old, self.state = self.state, new
        self.states.append(StateEvent(self.tick(), new.label, cause))
        self.log.info("drive: %s -> %s (%s) at tick %d", old.label, new.label, cause,
                      self.tick())
        if new is State.OPERATION_ENABLED:
            self.ever_enabled = True
            self.streak = 0
            dt = cia402.period_of(*self._interpolation())
            if dt != self.dt and self.running:  # a new period from here on
                self.t_base, self.k_base = self.s.t, self.k
            self.dt = dt
        elif new in RAMPS:
            self.ramp_cycles = 0
        self.statusword = self._statusword()

    def _apply_controlword(self, cw: int, why: str) -> None:
        prev, self.controlword = self.controlword, cw
        if cw == prev and cw & 0x8F == 0x0F and self.state is State.OPERATION_ENABLED:
            return  # enable operation, again: the cyclic path's case
        option = int(self.objects.get(eds.QUICK_STOP_OPTION))
        new = cia402.transition(self.state, cw, prev, option)
        if self.state is State.FAULT and new is State.SWITCH_ON_DISABLED:
            self._fault_reset(why)
            return
        wants_enable = cia402.command_of(cw) is cia402.Command.ENABLE_OPERATION
        if new is State.OPERATION_ENABLED and self.state is not new \
                and self._mode_display() != cia402.MODE_CST:
            new = State.SWITCHED_ON if self.state in (State.READY_TO_SWITCH_ON,
                                                      State.SWITCHED_ON) else self.state
            if not self.enable_refused:
                self.enable_refusals += 1
                self.log.warning("drive: enable operation refused: modes of operation "
                                 "0x6060 = %d, not 10 (CST); statusword warning bit set",
                                 self._mode_display())
            self.enable_refused = True
        elif not wants_enable or new is State.OPERATION_ENABLED:
            self.enable_refused = False
        if new is State.QUICK_STOP_ACTIVE and self.state is not new and option == 0:
            self._set_state(new, f"{why} controlword 0x{cw:04X}")
            new = State.SWITCH_ON_DISABLED  # option 0: torque off at once
            self.force, self.torque = 0.0, 0
        self._set_state(new, f"{why} controlword 0x{cw:04X}")
        self.statusword = self._statusword()

    # ------------------------------------------------------------------ faults

    def raise_fault(self, code: int, detail: str, force_emcy: bool = False) -> None:
        """A fault: EMCY, 0x603F, 0x1001, 0x1003, then the fault reaction."""
        if code in (cia402.ERR_SYNC_LOST, cia402.ERR_HEARTBEAT):
            self.causes.add(code)
        if self.state in (State.FAULT_REACTION_ACTIVE, State.FAULT) and code == self.error_code:
            return  # already reported
        self.faulted = True
        self.error(code)
        reason = FAULT_REASONS.get(code, f"0x{code:04X}")
        if self.first_fault is None:
            last = self.cmd_tick if self.cmd_tick >= 0 else None
            self.first_fault = (self.tick(), reason, last)
        self.log.error("drive: FAULT 0x%04X %s at tick %d: %s", code, cia402.error_text(code),
                       self.tick(), detail)
        self.send_emcy(code, force_emcy)
        if self.state in (State.FAULT_REACTION_ACTIVE, State.FAULT):
            return
        powered = self.state in POWERED and self.running
        self._set_state(State.FAULT_REACTION_ACTIVE, reason)
        if not powered:  # nothing to stop
            self.force, self.torque = 0.0, 0
            self._set_state(State.FAULT, "no torque to stop")

    def _fault_reset(self, why: str) -> None:
        if self.causes:
            self.log.warning("drive: fault reset refused (%s): cause still present: %s", why,
                             ", ".join(cia402.error_text(c) for c in sorted(self.causes)))
            return
        self.error_code, self.error_register = 0, 0
        self.send_emcy(0x0000)
        self._set_state(State.SWITCH_ON_DISABLED, f"fault reset ({why})")

    def on_heartbeat(self, now: int) -> None:
        """A heartbeat of the master: feeds the consumer, and the loss's cause is gone."""
        super().on_heartbeat(now)
        if self.hb_ms:
            self.causes.discard(cia402.ERR_HEARTBEAT)

    def sync_window_ns(self) -> int:
        """No SYNC for this long while enabled is the SYNC loss fault (lockstep: the
        lockstep timeout while the master paces the cycle, NMT OPERATIONAL; once it has
        ended the session no SYNC is coming, and a stop ramp goes on, on the drive's own
        timer, as in real time)."""
        if self.cfg.mode == "lockstep" and self.nmt is NmtState.OPERATIONAL:
            return round(self.cfg.lockstep_timeout * 1e9)
        o = self.objects
        return int(o.get(eds.SYNC_LOSS_PERIODS)) * int(o.get(eds.CYCLE_PERIOD)) * 1000

    @property
    def ramp_active(self) -> bool:
        """A stop ramp is still braking the axis."""
        return self.state is State.FAULT_REACTION_ACTIVE or (
            self.state is State.QUICK_STOP_ACTIVE and not self._stopped())

    def _stopped(self) -> bool:
        return abs(self.s.v) * self.scaling.increments_per_m <= \
            self.objects.get(eds.STANDSTILL_WINDOW)

    def next_deadline(self) -> int | None:
        """The next instant `poll` has something to do (None: nothing pending)."""
        due = []
        if self.free_running:
            due.append(self.free_due_ns)
        elif self.running and self.last_sync_ns is not None and (
                self.state is State.OPERATION_ENABLED or self.ramp_active):
            due.append(self.last_sync_ns + self.sync_window_ns())
        hb = self.heartbeat_deadline()
        if hb is not None:
            due.append(hb)
        return min(due) if due else None

    def poll(self, now: int) -> tuple[Any, ...] | None:
        """Timers: heartbeat loss, SYNC loss, the own timer of a stop without SYNC
        (one dt per dt of wall clock); returns a record row of an own-timer tick."""
        if self.rearm_requested:
            self.rearm_requested = False
            if self.state is State.FAULT:
                self._fault_reset("reset input SIGUSR1")
        if self.heartbeat_lost(now):  # re-armed by the next heartbeat
            self.raise_fault(cia402.ERR_HEARTBEAT, f"no heartbeat of node {self.hb_node} "
                             f"for {self.hb_ms} ms")
        if not self.running or self.last_sync_ns is None:
            return None
        if not self.free_running and now - self.last_sync_ns > self.sync_window_ns():
            if self.state is State.OPERATION_ENABLED:
                self.raise_fault(cia402.ERR_SYNC_LOST, f"no SYNC for "
                                 f"{(now - self.last_sync_ns) / 1e6:.1f} ms")
            if self.ramp_active:
                self.log.warning("drive: no SYNC: the stop continues on the drive's own timer")
                self.free_running, self.free_due_ns = True, now
        if self.free_running and now >= self.free_due_ns:
            row = self.cycle(now, 0, -1, synced=False)
            self.free_ticks += 1
            self.free_due_ns += round(self.dt * 1e9)
            if not self.ramp_active:
                self.free_running = False
                self.log.info("drive: stop ended on the own timer at tick %d", self.k)
            return row
        return None

    # ------------------------------------------------------------------ the cycle

    def on_sync(self, wake_ns: int, lateness_ns: int, counter: int | None
                ) -> tuple[Any, ...] | None:
        """One SYNC (already checked): the cycle; returns its record row (None before the
        plant clock runs)."""
        self.last_sync_ns = wake_ns
        self.causes.discard(cia402.ERR_SYNC_LOST)
        if self.free_running:
            self.free_running = False
            self.log.info("drive: SYNC again: the own timer stops at tick %d", self.k)
        return self.cycle(wake_ns, lateness_ns, counter or 0, synced=True)

    def cycle(self, wake_ns: int, lateness_ns: int, counter: int, synced: bool
              ) -> tuple[Any, ...] | None:
        running = self.running
        if running:  # (1) the previous period
            self._advance_plant()
        cmd_rx = -1  # (2) the RPDO data received since the previous SYNC
        if synced:
            if self.pending:
                for _n, (ch, values, arrival) in sorted(self.pending.items()):
                    self._apply_rpdo(ch, values, "RPDO")
                    cmd_rx = arrival
                self.pending.clear()
            if self.async_arrival is not None:
                cmd_rx, self.async_arrival = self.async_arrival, None
        fresh = cmd_rx >= 0
        if not running and self.state is State.OPERATION_ENABLED:
            self._start_plant_clock()
            running = True
        if fresh:
            self.cmd_tick = self.k - 1 if running else -1
        state = self.state  # (3) supervision
        if state in RAMPS and self.ramp_cycles >= 1:
            option = int(self.objects.get(eds.FAULT_REACTION_OPTION if state is
                                          State.FAULT_REACTION_ACTIVE else
                                          eds.QUICK_STOP_OPTION))
            if state is State.FAULT_REACTION_ACTIVE and (option == 0 or self._stopped()):
                self._set_state(State.FAULT, "fault reaction done")
            elif state is State.QUICK_STOP_ACTIVE and option in (1, 2) and self._stopped():
                self._set_state(State.SWITCH_ON_DISABLED, "quick stop done")
        if self.state is State.OPERATION_ENABLED and synced:
            self.oe_syncs += 1
            self.streak = 0 if fresh else self.streak + 1
            if not fresh:
                self.norpdo_syncs += 1
            if self.streak >= self.objects.get(eds.RPDO_TIMEOUT_PERIODS):
                self.raise_fault(cia402.ERR_RPDO_TIMEOUT, f"no RPDO for {self.streak} SYNCs")
        state = self.state  # (4) the force over the coming period
        sc = self.scaling
        if state is State.OPERATION_ENABLED:
            lim = sc.max_torque_permille
            torque = max(-lim, min(lim, self.target))
        elif state in RAMPS:
            self.ramp_cycles += 1
            reaction = self.objects.get(eds.FAULT_REACTION_OPTION) if state is not \
                State.QUICK_STOP_ACTIVE else 1
            torque = self._brake() if reaction else 0
        else:
            torque = 0
        self.torque, self.force = torque, torque * self.npp
        s = self.s  # (5) the sample at this SYNC, the TPDOs
        self.pos, self.vel = sc.increments(s.x), sc.increments(s.v)
        self.statusword = self._statusword()
        fb_tx = now_ns()
        if synced and self.nmt is NmtState.OPERATIONAL:
            self.send_tpdos(self._tpdo_values)
        if not running:  # (6) the record row
            return None
        late = 0 if fresh else 1
        return (self.k, s.t, s.x, s.v, s.z, self.force, self.plant.friction(s),
                self.cmd_tick if self.cmd_tick >= 0 else -1, late,
                int(MODE_OF.get(self.state, Mode.INIT)), wake_ns, lateness_ns, fb_tx,
                fb_tx - wake_ns, cmd_rx, self.statusword, self.target, counter)

    def _start_plant_clock(self) -> None:
        """Tick 0, t = 0: the plant runs from here, one dt per SYNC."""
        self.running = True
        self.k, self.t_base, self.k_base = 0, 0.0, 0
        self.s = PlantState(self.s.x, self.s.v, self.s.z, self.s.ua, 0.0, self.s.h)
        self.log.info("drive: plant clock starts, dt %g s", self.dt)

    def _advance_plant(self) -> None:
        """The plant over the period that ends now, with the force decided at its start;
        t pinned to k dt (from the last change of period), as `drives.own` does."""
        s = self.plant.advance(self.s, self.force, self.dt)
        self.k += 1
        self.s = PlantState(s.x, s.v, s.z, s.ua,
                            self.t_base + (self.k - self.k_base) * self.dt, s.h)

    def _brake(self) -> int:
        """The stop ramp's torque: -m v / dt, limited to +-m 0x6085 and +-0x6072."""
        m = self.plant.params.m
        decel = self.objects.get(eds.QUICK_STOP_DECELERATION) / self.scaling.increments_per_m
        brake = max(-m * decel, min(m * decel, -m * self.s.v / self.dt))
        return self.scaling.torque_permille(brake)

    # ------------------------------------------------------------------ outputs

    @property
    def mode(self) -> Mode:
        return MODE_OF.get(self.state, Mode.INIT)
