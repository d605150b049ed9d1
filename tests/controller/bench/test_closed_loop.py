"""The offline bench (controller.bench.closed_loop): timing model, trace columns, the CAN
wire model (quantised feedback and force, held commands), trace.csv."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.bench.closed_loop import (
    TRACE_COLUMNS,
    WIRE_COLUMNS,
    WireModel,
    run_closed_loop,
    write_trace_csv,
)
from controller.bus.own import dbc, frames
from controller.law.pid import PID
from controller.law.reference import Reference, task
from controller.runtime.records import read_float_columns
from plant_emulator.plant.stepper import Plant


def _bitwise(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.all(a.view(np.int64) == b.view(np.int64)))


def test_trace_has_one_row_per_tick_on_the_grid() -> None:
    tr = run_closed_loop(PID(dt=2e-3), Plant(), Reference(task("step")), 0.5)
    assert tuple(tr.names[:len(TRACE_COLUMNS)]) == TRACE_COLUMNS
    assert len(tr["t"]) == 250 and tr["t"][1] == 2e-3 and tr["t"][-1] == 249 * 2e-3
    assert {"integral", "u_linear"} <= set(tr.names)  # the controller's telemetry
    with pytest.raises(ValueError, match="shorter than one period"):
        run_closed_loop(PID(dt=1e-3), Plant(), Reference(task("step")), 1e-4)


@pytest.mark.parametrize("value", [0.0, 1e-7, -0.3, 1.23456789, 3.999999, -4.2, 5.0])
def test_wire_model_is_the_codec_round_trip(value: float) -> None:
    wire = WireModel.can()
    fb = frames.decode(*frames.encode_feedback(frames.Feedback(value, -value, 3),
                                               saturate=True), 8)
    assert isinstance(fb, frames.Feedback)
    assert wire.feedback(value, -value) == (fb.position, fb.velocity)
    cmd = frames.decode(*frames.encode_force_command(frames.ForceCommand(100 * value, 3, 1),
                                                     saturate=True), 8)
    assert isinstance(cmd, frames.ForceCommand)
    assert wire.force(100 * value) == cmd.force


def test_an_ideal_wire_changes_nothing_and_adds_the_wire_columns() -> None:
    ref = Reference(task("step"))
    plain = run_closed_loop(PID(dt=1e-3), Plant(), ref, 0.5)
    ideal = run_closed_loop(PID(dt=1e-3), Plant(), ref, 0.5,
                            wire=WireModel(lambda x, v: (x, v), lambda u: u))
    assert not set(WIRE_COLUMNS) & set(plain.names)
    for name in plain.names:
        assert _bitwise(plain[name], ideal[name]), name
    assert _bitwise(ideal["u_applied"], ideal["u"])


def test_held_commands_replay_what_the_drive_applied() -> None:
    ref = Reference(task("step"))
    off = run_closed_loop(PID(dt=1e-3), Plant(), ref, 0.5, wire=WireModel.can([-1] * 500))
    assert np.all(off["u_applied"] == 0.0) and math.isclose(off["x"][-1], 0.0, abs_tol=1e-6)
    late = run_closed_loop(PID(dt=1e-3), Plant(), ref, 0.1,
                           wire=WireModel.can([max(k - 1, -1) for k in range(100)]))
    wire = WireModel.can()
    assert late["u_applied"][0] == 0.0 and late["u_applied"][5] == wire.force(late["u"][4])
    with pytest.raises(ValueError, match="future tick"):
        run_closed_loop(PID(dt=1e-3), Plant(), ref, 0.01,
                        wire=WireModel.can([k + 1 for k in range(10)]))


def test_trace_csv_keeps_ten_significant_digits(tmp_path) -> None:
    tr = run_closed_loop(PID(dt=1e-3), Plant(), Reference(task("ramp")), 0.2)
    path = write_trace_csv(tmp_path / "trace.csv", tr)
    back = read_float_columns(path)
    assert list(back) == tr.names
    for name in tr.names:
        assert np.allclose(back[name], tr[name], rtol=1e-9, atol=0.0), name
    assert dbc.signal_format("FEEDBACK", "Position").frac_bits == 21


def test_the_cia402_wire_quantises_to_increments_and_per_mille_one_period_late() -> None:
    """CST: x, v in whole increments, u as target torque in per mille (rounded half away
    from zero, limited to 0x6072), applied one SYNC later (zero over the first period)."""
    from controller.bus.canopen.cia402 import AxisScaling

    scaling = AxisScaling(increments_per_m=10_000_000, rated_torque_mnm=100,
                          force_per_torque=100.0, max_torque_permille=300)
    tr = run_closed_loop(PID(dt=1e-3), Plant(), Reference(task("step")), 0.3,
                         wire=WireModel.cia402(scaling))
    inc = np.round(tr["x"] * 1e7)
    assert np.array_equal(tr["x_meas"], inc / 1e7)
    assert np.array_equal(tr["v_meas"], np.round(tr["v"] * 1e7) / 1e7)
    expected = np.concatenate([[0.0], [scaling.force_n(scaling.torque_permille(u))
                                       for u in tr["u"][:-1]]])
    assert np.array_equal(tr["u_applied"], expected)
    assert tr["u"][0] > 3.0 and tr["u_applied"][1] == 3.0  # the step saturates at 0x6072
    delayed = run_closed_loop(PID(dt=1e-3), Plant(), Reference(task("step")), 0.3,
                              wire=WireModel.cia402(scaling, applied=list(range(300))))
    assert delayed["u_applied"][0] == 3.0  # replaying a record that applied tick k at k


def test_a_tick_the_master_had_no_sample_of_is_no_step_of_the_replay() -> None:
    """CiA 402 real time: a cycle whose TPDOs came after the next SYNC has no sample; the
    master's controller skips it (its record NaN there) and the drive holds the command
    before. The replay does the same: NaN columns at that tick, and the controller's other
    steps are those of a PID that never saw it."""
    from controller.bus.canopen.cia402 import AxisScaling
    from controller.law.reference import reference_for

    scaling = AxisScaling(increments_per_m=10_000_000, rated_torque_mnm=100,
                          force_per_torque=100.0, max_torque_permille=300)
    ref = Reference(task("ramp"))
    n, gone = 200, 50
    answered = [k != gone for k in range(n)]
    applied = [k - 1 if k != gone + 1 else gone - 1 for k in range(n)]  # held at gone + 1
    tr = run_closed_loop(PID(dt=1e-3), Plant(), ref, n * 1e-3,
                         wire=WireModel.cia402(scaling, applied, answered))
    full = run_closed_loop(PID(dt=1e-3), Plant(), ref, n * 1e-3,
                           wire=WireModel.cia402(scaling, applied))
    for name in ("u", "x_meas", "v_meas"):
        assert math.isnan(tr[name][gone]) and not np.any(np.isnan(np.delete(tr[name], gone)))
    assert _bitwise(tr["u"][:gone], full["u"][:gone])
    assert tr["u"][gone + 1] != full["u"][gone + 1]
    pid, u = PID(dt=1e-3), []
    for k in range(n):
        if k != gone:
            u.append(pid.step(tr["x_meas"][k], tr["v_meas"][k],
                              reference_for(pid, ref, k * 1e-3)))
    assert _bitwise(np.delete(tr["u"], gone), np.array(u))
    assert tr["u_applied"][gone + 1] == tr["u_applied"][gone]  # the drive held tick gone - 1
    # CI: the command of tick gone - 1 came after SYNC gone, and the drive (labelling by
    # arrival) recorded it as tick gone's: what it applied is the last command sent
    late = [k - 1 if k != gone + 2 else gone for k in range(n)]
    tr2 = run_closed_loop(PID(dt=1e-3), Plant(), ref, n * 1e-3,
                          wire=WireModel.cia402(scaling, late, answered))
    assert tr2["u_applied"][gone + 2] == scaling.force_n(scaling.torque_permille(
        tr2["u"][gone - 1]))
    with pytest.raises(ValueError, match="answered has 10 entries"):
        run_closed_loop(PID(dt=1e-3), Plant(), ref, 0.02,
                        wire=WireModel.cia402(scaling, answered=[True] * 10))
