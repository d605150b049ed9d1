"""A datagram that is no CAN frame, sent to python-can's udp_multicast group: what a noisy
or foreign sender puts on the udp bus (the hardening probe's case: a "frame" of DLC 10,
which python-can's decoder refuses, so ``bus.recv`` raises CanOperationError)."""

from __future__ import annotations

import socket
from collections.abc import Mapping

import msgpack

from controller.bus.transport import free_udp_port, loopback_settings, multicast_selftest


def udp_settings() -> dict[str, object]:
    """A fresh loopback udp_multicast bus configuration (checked to work here)."""
    settings = loopback_settings(free_udp_port())
    multicast_selftest(settings)
    return settings


def dlc10_datagram() -> bytes:
    """python-can's udp_multicast encoding of a classic frame with DLC 10 (invalid)."""
    return msgpack.packb({"timestamp": 0.0, "arbitration_id": 0x123, "is_extended_id": False,
                          "is_remote_frame": False, "is_error_frame": False, "channel": None,
                          "dlc": 10, "data": bytes(10), "is_fd": False,
                          "bitrate_switch": False, "error_state_indicator": False},
                         use_bin_type=True)


def send_datagram(settings: Mapping[str, object], payload: bytes) -> None:
    """One raw datagram to the bus's group and port (TTL 0: this host only)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
        sock.sendto(payload, (str(settings["channel"]), int(settings["port"])))  # type: ignore[call-overload]
