"""The drive profiles' one seam: every profile is known on the three sides (harness,
controller node, emulated drive) under one name, and the harness' profile decides the
nodes' order and options (`controller.bench.profiles`). No bus: the command lines only."""

from __future__ import annotations

import pytest

from controller.bench.profiles import PROFILES, HilConfig, controller_args, drive_args
from controller.bench.scenario import Scenario
from controller.drives import base
from plant_emulator import drives

SCENARIO = Scenario("ramp", "pid", duration=1.0, rate_hz=250.0)


def test_each_profile_is_one_name_on_every_side() -> None:
    assert set(PROFILES) == set(base.PROFILES) == set(drives.PROFILES) == \
        set(drives.ONLY_OPTIONS)
    for name in PROFILES:
        assert PROFILES[name].name == name
        assert base.node_profile(name).name == name
        assert drives.emulator_profile(name).name == name
        # the firmware's C frame layer: the harness and the node agree on which
        assert base.node_profile(name).c_cycle == PROFILES[name].c_cycle


def test_the_own_profile_starts_the_drive_last_and_the_cia402_one_first() -> None:
    """This project's drive starts its ticks at once (the controller must listen); a
    CiA 402 drive waits, on the bus, for its master to reset it."""
    assert PROFILES["friction-hil"].start_order[-1] == "drive"
    assert PROFILES["cia402"].start_order[0] == "drive"
    for p in PROFILES.values():
        assert sorted(p.start_order) == ["controller", "drive", "injector"]


def test_the_nodes_options_follow_the_profile() -> None:
    own = HilConfig(SCENARIO, "lockstep")
    cia = HilConfig(SCENARIO, "lockstep", drive="cia402", node_id=7)
    assert "--drive" not in controller_args(own) and "--drive" not in drive_args(own)
    c = controller_args(cia)
    assert c[c.index("--drive"):c.index("--drive") + 4] == ["--drive", "cia402",
                                                             "--node-id", "7"]
    d = drive_args(cia, 30.0)
    assert d[:6] == ["-m", "plant_emulator", "--drive", "cia402", "--node-id", "7"]
    assert "--exit-on-session-end" in d and "--rate" not in d
    assert d[d.index("--idle-exit") + 1] == repr(30.0 + cia.lockstep_timeout)
    o = drive_args(own)
    assert o[o.index("--rate") + 1] == "250.0" and "--node-id" not in o
    assert PROFILES["cia402"].injector_args(cia) == ["--node-id", "7"]
    assert PROFILES["friction-hil"].injector_args(own) == []


def test_the_safe_stop_and_the_command_delay_are_the_profiles() -> None:
    own = HilConfig(SCENARIO, "realtime", cmd_timeout_cycles=8)
    cia = HilConfig(SCENARIO, "realtime", drive="cia402")
    assert own.profile.safe_stop_s(own) == pytest.approx(10 / 250.0)
    assert (own.profile.safe_stop_marker, cia.profile.safe_stop_marker) == (
        "SAFE TORQUE OFF", "FAULT REACTION")
    assert (own.profile.command_delay, cia.profile.command_delay) == (0, 1)
    assert own.scaling is None and cia.scaling is not None


@pytest.mark.parametrize(("kw", "message"), [
    ({"drive": "cia402", "node_id": 127}, "--node-id must be in 1..126"),
    ({"drive": "cia402", "inject": ("nope",)}, "--drive cia402 injects only"),
    ({"drive": "cia402", "mode": "lockstep", "c_cycle": True},
     "--c-cycle needs --drive friction-hil"),
    ({"drive": "vendor"}, "--drive must be friction-hil or cia402"),
])
def test_a_profile_checks_its_own_options(kw: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        HilConfig(SCENARIO, **kw)  # type: ignore[arg-type]
