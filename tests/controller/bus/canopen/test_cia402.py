"""The CiA 402 profile: state machine, words, units."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.bus.canopen import cia402
from controller.bus.canopen.cia402 import (
    AxisScaling,
    Command,
    State,
    command_of,
    state_of,
    transition,
)


def test_every_state_statusword_decodes_back_and_masks_are_the_profiles() -> None:
    masks = {State.SWITCH_ON_DISABLED: (0x4F, 0x40), State.READY_TO_SWITCH_ON: (0x6F, 0x21),
             State.SWITCHED_ON: (0x6F, 0x23), State.OPERATION_ENABLED: (0x6F, 0x27),
             State.QUICK_STOP_ACTIVE: (0x6F, 0x07), State.FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
             State.FAULT: (0x4F, 0x08), State.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00)}
    for state, mv in masks.items():
        assert state.value == mv
        for flags in ({}, {"warning": True}, {"internal_limit": True, "follows_target": True}):
            assert state_of(cia402.statusword_of(state, **flags)) is state


@given(st.integers(0, 0xFFFF))
def test_at_most_one_state_matches_any_statusword(word: int) -> None:
    matches = [s for s in State if word & s.value[0] == s.value[1]]
    assert len(matches) <= 1
    assert state_of(word) == (matches[0] if matches else None)


def test_controlword_commands() -> None:
    assert command_of(0x06) is Command.SHUTDOWN and command_of(0x0E) is Command.SHUTDOWN
    assert command_of(0x07) is Command.SWITCH_ON and command_of(0x0F) is \
        Command.ENABLE_OPERATION
    assert command_of(0x00) is Command.DISABLE_VOLTAGE and command_of(0x0D) is \
        Command.DISABLE_VOLTAGE
    assert command_of(0x02) is Command.QUICK_STOP and command_of(0x0B) is Command.QUICK_STOP
    assert command_of(0x80) is Command.FAULT_RESET and command_of(0x8F) is Command.FAULT_RESET


def _walk(state: State, steps: int = 8) -> list[State]:
    seen = [state]
    prev = 0
    for _ in range(steps):
        cmd = cia402.walk_command(state)
        assert cmd is not None
        state = transition(state, cmd.word, prev)
        prev = cmd.word
        seen.append(state)
        if state is State.OPERATION_ENABLED:
            break
    return seen


def test_the_masters_walk_reaches_operation_enabled_from_every_reachable_state() -> None:
    assert _walk(State.SWITCH_ON_DISABLED) == [State.SWITCH_ON_DISABLED,
                                               State.READY_TO_SWITCH_ON, State.SWITCHED_ON,
                                               State.OPERATION_ENABLED]
    assert _walk(State.FAULT)[:2] == [State.FAULT, State.SWITCH_ON_DISABLED]
    assert _walk(State.QUICK_STOP_ACTIVE)[-1] is State.OPERATION_ENABLED


def test_transitions_of_the_profile() -> None:
    oe, so = State.OPERATION_ENABLED, State.SWITCHED_ON
    assert transition(oe, 0x07, 0x0F) is so  # 5 disable operation
    assert transition(oe, 0x06, 0x0F) is State.READY_TO_SWITCH_ON  # 8
    assert transition(oe, 0x00, 0x0F) is State.SWITCH_ON_DISABLED  # 9
    assert transition(oe, 0x02, 0x0F) is State.QUICK_STOP_ACTIVE  # 11
    assert transition(State.QUICK_STOP_ACTIVE, 0x0F, 0x02, 6) is oe  # 16 (option 5..8)
    assert transition(State.QUICK_STOP_ACTIVE, 0x0F, 0x02, 2) is State.QUICK_STOP_ACTIVE
    assert transition(State.SWITCH_ON_DISABLED, 0x0F, 0) is State.SWITCH_ON_DISABLED
    # fault reset acts on the rising edge of bit 7 only
    assert transition(State.FAULT, 0x80, 0x00) is State.SWITCH_ON_DISABLED
    assert transition(State.FAULT, 0x80, 0x80) is State.FAULT
    assert transition(State.FAULT, 0x0F, 0x00) is State.FAULT
    # nothing leaves the fault reaction but the drive itself
    for word in (0x00, 0x06, 0x0F, 0x80):
        assert transition(State.FAULT_REACTION_ACTIVE, word, 0) is State.FAULT_REACTION_ACTIVE


@given(st.sampled_from(list(State)), st.integers(0, 0xFFFF), st.integers(0, 0xFFFF))
def test_torque_is_enabled_only_through_the_profiles_paths(state: State, word: int,
                                                           prev: int) -> None:
    nxt = transition(state, word, prev, 2)
    if nxt is State.OPERATION_ENABLED and state is not State.OPERATION_ENABLED:
        assert state in (State.SWITCHED_ON, State.READY_TO_SWITCH_ON)
        assert word & 0x8F == 0x0F  # enable operation, no fault reset bit


def test_interpolation_period() -> None:
    assert cia402.interpolation_period(1e-3) == (1, -3)
    assert cia402.period_of(*cia402.interpolation_period(0.04)) == pytest.approx(0.04)
    assert cia402.period_of(*cia402.interpolation_period(4e-4)) == pytest.approx(4e-4)
    with pytest.raises(ValueError, match="0x60C2"):
        cia402.interpolation_period(1 / 3)


def test_axis_scaling_units_and_limits() -> None:
    s = AxisScaling()
    assert s.newton_per_permille == 0.01 and s.max_force_n == 50.0
    assert s.torque_permille(1.234) == 123 and s.torque_permille(-0.005) == -1
    assert s.torque_permille(1e9) == 5000 and s.torque_permille(-math.inf) == -5000
    assert s.increments(1e-7) == 1 and s.metres(10_000_000) == 1.0
    assert s.increments(1e6) == 2**31 - 1
    with pytest.raises(ValueError):
        s.torque_permille(math.nan)
    for bad in ({"increments_per_m": 0}, {"rated_torque_mnm": 0},
                {"force_per_torque": math.inf}, {"max_torque_permille": 40000}):
        with pytest.raises(ValueError):
            AxisScaling(**bad)
