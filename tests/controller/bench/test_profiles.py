"""The drive profiles' one seam: every profile is known on the three sides (harness,
controller node, emulated drive) under one name, and the harness' profile decides the
nodes' order and options (`controller.bench.profiles`). No bus: the command lines only."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.bench.profiles import (
    PROFILES,
    HilConfig,
    controller_args,
    controller_options,
    drive_args,
    drive_options,
)
from controller.bench.scenario import Scenario
from controller.drives import base
from controller.runtime.records import read_json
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


def test_the_nodes_options_follow_the_profile(tmp_path: Path) -> None:
    own = HilConfig(SCENARIO, "lockstep")
    cia = HilConfig(SCENARIO, "lockstep", drive="cia402", node_id=7)
    assert "drive" not in controller_options(own) and "drive" not in drive_options(own)
    c = controller_options(cia)
    assert (c["drive"], c["node_id"]) == ("cia402", 7)
    d = drive_options(cia, 30.0)
    assert (d["drive"], d["node_id"], d["exit_on_session_end"]) == ("cia402", 7, True)
    assert "rate" not in d and d["idle_exit"] == 30.0 + cia.lockstep_timeout
    o = drive_options(own)
    assert o["rate"] == 250.0 and "node_id" not in o
    assert PROFILES["cia402"].injector_args(cia) == ["--node-id", "7"]
    assert PROFILES["friction-hil"].injector_args(own) == []
    # the command lines: the document, and nothing re-spelled
    assert controller_args(cia, tmp_path / "c.json") == [
        "-m", "controller", "run", "--config-json", str(tmp_path / "c.json")]
    assert drive_args(cia, tmp_path / "d.json") == [
        "-m", "plant_emulator", "--config-json", str(tmp_path / "d.json")]
    assert read_json(tmp_path / "d.json")["options"] == drive_options(cia)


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
