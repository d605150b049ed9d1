"""Opening the bus (controller.bus.transport, controller.bus.options): python-can config
files, explicit values over the file, the loopback settings, clear errors."""

from __future__ import annotations

import argparse
import socket
from pathlib import Path

import can
import pytest

from controller.bus.options import add_bus_arguments, bus_from_args
from controller.bus.transport import (
    LOOPBACK_GROUP,
    TransportError,
    bus_kwargs,
    loopback_settings,
    open_bus,
    select_transport,
    socketcan_status,
    write_bus_config,
)


def test_explicit_values_win_over_the_config_file(tmp_path: Path) -> None:
    conf = write_bus_config(tmp_path / "bus.conf", {"interface": "virtual", "channel": "a",
                                                    "bitrate": 500000})
    kw = bus_kwargs(channel="b", config=conf)
    assert kw["interface"] == "virtual" and kw["channel"] == "b" and kw["ignore_config"]
    assert int(kw["bitrate"]) == 500000
    with pytest.raises(TransportError, match="not found"):
        bus_kwargs(config=tmp_path / "missing.conf")


def test_open_bus_on_python_cans_virtual_interface_round_trips_a_frame() -> None:
    a = open_bus(interface="virtual", channel="t-transport", ignore_config=True)
    b = open_bus(interface="virtual", channel="t-transport", ignore_config=True)
    try:
        a.send(can.Message(arbitration_id=0x10, data=b"\x01\x02", is_extended_id=False))
        msg = b.recv(1.0)
        assert msg is not None and bytes(msg.data) == b"\x01\x02"
    finally:
        a.shutdown()
        b.shutdown()


def test_an_unknown_interface_is_a_transport_error() -> None:
    with pytest.raises(TransportError, match="cannot open CAN bus"):
        open_bus(interface="no-such-interface", channel="x", ignore_config=True)


def test_bus_options_parse_into_a_bus(tmp_path: Path) -> None:
    p = argparse.ArgumentParser()
    add_bus_arguments(p)
    conf = write_bus_config(tmp_path / "bus.conf", {"interface": "virtual", "channel": "opt"})
    bus = bus_from_args(p.parse_args(["--bus-config", str(conf)]))
    try:
        assert bus.channel_info.startswith("Virtual")
    finally:
        bus.shutdown()


def test_loopback_settings_stay_on_the_host() -> None:
    s = loopback_settings(40000)
    assert s == {"interface": "udp_multicast", "channel": LOOPBACK_GROUP, "port": 40000,
                 "hop_limit": 0, "fd": False}


def test_socketcan_status_names_the_reason() -> None:
    ok, reason = socketcan_status()
    if hasattr(socket, "AF_CAN"):
        try:
            socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
            expected = True
        except OSError:
            expected = False
    else:
        expected = False
    assert ok is expected and (ok or reason)


def test_unknown_transport_is_refused() -> None:
    with pytest.raises(TransportError):
        select_transport("carrier-pigeon")  # type: ignore[arg-type]
