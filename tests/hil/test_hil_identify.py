"""Commissioning through the HIL in lockstep: ``python -m controller identify`` (the
experiments as the node's law) against the emulated drive of each profile recovers the
example axis (AXIS) within the stated tolerances, and its record equals the offline run of the
same experiments through that profile's wire model. A short plan (6 speeds, fast ramps,
31 s simulated at 1 kHz): about 45 s per profile here (udp loopback, 2 cores)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hil_helpers import REPORT

from controller.analysis.identify_fit import identify
from controller.bench.identify_hil import run_identify_hil
from controller.bench.identify_run import run_identification
from controller.law.experiments import IdentifySettings, Window, plan_experiments
from plant_emulator.plant.params import PlantParams

AXIS = PlantParams(m=2.5, alpha0=0.6, alpha1=0.9, v0=3e-3, b=1.2)
SHORT = IdentifySettings(n_speeds=6, ramp_rate=4.0, rest=0.2, presliding_periods=3)
TOLERANCE = {"m": 0.05, "alpha0": 0.05, "b": 0.05, "alpha1": 0.10, "v0": 0.10,
             "sigma0": 0.30}


@pytest.mark.parametrize("profile", ["cia402", "friction-hil"])
def test_identify_in_lockstep_recovers_the_axis(hil_env, tmp_path, profile: str) -> None:
    plan = plan_experiments(Window(force_limit=4.0), SHORT, dt=1e-3)
    cols, delay, encoder, fault = run_identify_hil(plan, AXIS, profile, "lockstep",
                                                   tmp_path, hil_env.transport)
    assert fault is None
    assert len(cols["t"]) == plan.ticks
    r = identify(cols, plan, delay, encoder)
    assert r.problems == []
    st = r.stribeck
    got = {"m": r.mass.value, "alpha0": st.alpha0.value, "b": st.b.value,
           "alpha1": st.alpha1.value, "v0": st.v0.value, "sigma0": r.sigma0.value}
    errors = {k: v / getattr(AXIS, k) - 1 for k, v in got.items()}
    for name, err in errors.items():
        assert abs(err) < TOLERANCE[name], (name, got[name])
    # the same experiment code offline through the profile's wire model: the same record
    offline, _, _ = run_identification(plan, AXIS, profile)
    for name in ("x_meas", "v_meas", "u"):
        np.testing.assert_array_equal(cols[name], offline[name], err_msg=name)
    REPORT.append(f"identify lockstep {profile}: {plan.ticks} ticks, bit-exact with the "
                  "offline wire bench; errors " + ", ".join(
                      f"{k} {100 * v:+.2f} %" for k, v in errors.items()))


def test_a_drive_fault_mid_experiment_keeps_the_data_and_exits_1(hil_env, tmp_path) -> None:
    """RPDOs of the wrong length make the emulated CiA 402 drive fault (EMCY, fault
    reaction): the master latches as in run, the record up to the fault is kept, fitted as
    far as it goes and reported as partial; exit code 1. About 15 s."""
    from controller.cli.identify import finish

    plan = plan_experiments(Window(force_limit=4.0), SHORT, dt=1e-3)
    cols, delay, encoder, fault = run_identify_hil(plan, AXIS, "cia402", "lockstep",
                                                   tmp_path, hil_env.transport,
                                                   inject=("rpdo-dlc",))
    assert fault is not None and "PEER_FAULT" in fault
    assert 0 < len(cols["t"]) < plan.ticks
    code = finish(plan, cols, delay, encoder, tmp_path / "report", "test", AXIS, fault)
    assert code == 1
    doc = json.loads((tmp_path / "report" / "identify.json").read_text())
    assert doc["status"] == "partial"
    assert doc["problems"][0].startswith("fault: PEER_FAULT")
    assert any("the record stops at" in p for p in doc["problems"])
    assert (tmp_path / "report" / "record.csv").stat().st_size > 100
