"""The DBC as a user's tool sees it (controller.bus.own.dbc): bus type and baud rate, value
tables of every fault flag, the schedule's attributes and the comments that matter."""

from __future__ import annotations

import cantools

from controller.bus.own import dbc, frames


def _db() -> cantools.database.can.Database:
    db = cantools.database.load_file(dbc.dbc_path(), strict=True)
    assert isinstance(db, cantools.database.can.Database)
    return db


def test_bus_type_and_baud_rate_are_declared() -> None:
    attrs = _db().dbc.attributes  # type: ignore[union-attr]
    assert attrs["BusType"].value == "CAN" and attrs["Baudrate"].value == 1_000_000


def test_every_fault_flag_has_a_value_table() -> None:
    db = _db()
    for name in ("DRIVE_STATUS", "CTRL_STATUS"):
        msg = db.get_message_by_name(name)
        for flag in frames.Fault:
            sig = msg.get_signal_by_name("Flt_" + "".join(p.capitalize() for p in
                                                          (flag.name or "").split("_")))
            assert {k: str(v) for k, v in sig.choices.items()} == {  # type: ignore[union-attr]
                0: "ok", 1: (flag.name or "").lower()}


def test_a_decoder_with_choices_names_the_fault() -> None:
    """A tool that decodes with the DBC's value tables (cantools' default) reads names."""
    frame = frames.encode_status(frames.Status("CONTROLLER", frames.Mode.FAULT,
                                               frames.Fault.PEER_FAULT, 3, 1))
    decoded = _db().decode_message(frame.arbitration_id, frame.data)
    assert str(decoded["Flt_PeerFault"]) == "peer_fault" and str(decoded["Mode"]) == "FAULT"
    assert str(decoded["Flt_CmdTimeout"]) == "ok"


def test_comments_say_what_the_cycle_times_and_the_force_range_mean() -> None:
    db = _db()
    tele = db.get_message_by_name("CTRL_TELEMETRY")
    assert "400 frames/s at 1 kHz" in (tele.comment or "")
    force = db.get_message_by_name("FORCE_CMD").get_signal_by_name("Force")
    assert "wire's range only" in (force.comment or "") and "--force-limit" in force.comment
