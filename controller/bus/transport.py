"""Opening the CAN bus, and the two test transports of the HIL harness.

Nodes open their bus with `open_bus` from any python-can interface and channel, or from a
python-can config file (``can.util.load_config``), so the same command runs on a real
drive (``--interface socketcan --channel can0``).

Test transports (`select_transport`):

- ``socketcan``: SocketCAN ``vcan0`` (created with ``ip link add dev vcan0 type vcan`` when
  missing, if this process is root and the kernel has vcan).
- ``udp-loopback``: python-can's ``udp_multicast`` interface confined to loopback: the
  calling process moves into a private network namespace whose only interface is ``lo``
  (`enter_loopback_netns`), brings ``lo`` up and routes 224.0.0.0/4 to it (without that
  route joining a group fails with ENODEV), with TTL 0 on top. Processes started from it
  inherit the namespace, so nothing can reach a real network interface.

The udp transport loops every frame back to its sender (IP_MULTICAST_LOOP is what lets
the other processes on the host see it), unlike SocketCAN; nodes therefore ignore the IDs
they transmit themselves.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import random
import shutil
import socket
import subprocess
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import can

SOCKETCAN = "socketcan"
UDP_MULTICAST = "udp_multicast"
#: IPv4 multicast group of the loopback transport (administratively scoped).
LOOPBACK_GROUP = "239.74.163.2"
CLONE_NEWNET = 0x40000000
CLONE_NEWUSER = 0x10000000
RCVBUF_BYTES = 8 << 20

TransportKind = Literal["auto", "socketcan", "udp-loopback"]


class TransportError(RuntimeError):
    """No usable bus for the requested transport."""


# ------------------------------------------------------------------------ opening


def bus_kwargs(interface: str | None = None, channel: str | None = None,
               bitrate: int | None = None, config: str | os.PathLike[str] | None = None,
               context: str | None = None, ignore_config: bool = False) -> dict[str, Any]:
    """Keyword arguments for ``can.Bus``: explicit values win over the config file's."""
    given = {k: v for k, v in (("interface", interface), ("channel", channel),
                               ("bitrate", bitrate)) if v is not None}
    if config is not None:
        if not Path(config).is_file():
            raise TransportError(f"python-can config file {config} not found")
        loaded = dict(can.util.load_config(path=config, config=given, context=context))
        return {**loaded, "ignore_config": True}
    return {**given, "config_context": context, "ignore_config": ignore_config}


NO_INTERFACE = ("no CAN interface given: pass --interface and --channel (e.g. --interface "
                "socketcan --channel can0) or --bus-config FILE (a python-can config file)")


def open_bus(rcvbuf: int | None = None, **kwargs: Any) -> can.BusABC:
    """``can.Bus(**bus_kwargs(...))``; optionally enlarge the receive buffer."""
    kw = bus_kwargs(**kwargs)
    if not kw.get("interface") and not kw.get("ignore_config"):
        try:  # python-can's own sources: ~/can.conf, CAN_INTERFACE, ...
            found = can.util.load_config(context=kw.get("config_context"))
        except (can.CanError, ValueError):
            found = {}
        if not found.get("interface"):
            raise TransportError(NO_INTERFACE)
    elif not kw.get("interface"):
        raise TransportError(NO_INTERFACE)
    try:
        bus = can.Bus(**kw)
    except (can.CanError, ValueError, OSError, NotImplementedError, ImportError) as exc:
        raise TransportError(f"cannot open CAN bus {kwargs}: {exc}") from exc
    if rcvbuf:
        set_rcvbuf(bus, rcvbuf)
    return bus


def bus_socket(bus: can.BusABC) -> socket.socket | None:
    """The OS socket under a socketcan or udp_multicast bus (None for others)."""
    sock = getattr(bus, "socket", None)
    if isinstance(sock, socket.socket):
        return sock
    inner = getattr(getattr(bus, "_multicast", None), "_socket", None)
    return inner if isinstance(inner, socket.socket) else None


def set_rcvbuf(bus: can.BusABC, nbytes: int) -> int | None:
    """Enlarge the socket receive buffer (SO_RCVBUFFORCE as root); returns the new size."""
    sock = bus_socket(bus)
    if sock is None:
        return None
    force = getattr(socket, "SO_RCVBUFFORCE", 33)
    try:
        sock.setsockopt(socket.SOL_SOCKET, force, nbytes)
    except OSError:
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, nbytes)
        except OSError:
            return None
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def write_bus_config(path: Path, settings: Mapping[str, object]) -> Path:
    """A python-can config file with one [default] section."""
    lines = ["[default]", *(f"{k} = {v}" for k, v in settings.items())]
    path.write_text("\n".join(lines) + "\n")
    return path


# --------------------------------------------------------------------- socketcan


def socketcan_status() -> tuple[bool, str]:
    """(True, "") if this kernel opens AF_CAN raw sockets, else (False, reason)."""
    if not hasattr(socket, "AF_CAN"):
        return False, "this Python has no AF_CAN"
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        return False, f"AF_CAN socket fails: errno {exc.errno} ({os.strerror(exc.errno or 0)})"
    return True, ""


def interfaces() -> list[str]:
    """Network interfaces of this process' network namespace."""
    return [name for _i, name in socket.if_nameindex()]


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    ip = shutil.which("ip") or "/sbin/ip"
    return subprocess.run([ip, *args], capture_output=True, text=True, check=False)


def ensure_vcan(name: str = "vcan0") -> str:
    """Make sure `name` exists and is up; returns a notice ("" if it was already up)."""
    notice = ""
    if name not in interfaces():
        if os.geteuid() != 0:
            raise TransportError(f"{name} does not exist and this process is not root")
        res = _ip("link", "add", "dev", name, "type", "vcan")
        if res.returncode:
            raise TransportError(f"cannot create {name}: {res.stderr.strip()}")
        notice = f"created {name}"
    if not Path(f"/sys/class/net/{name}/flags").exists() or _is_down(name):
        res = _ip("link", "set", name, "up")
        if res.returncode:
            raise TransportError(f"cannot bring {name} up: {res.stderr.strip()}")
    return notice


def _is_down(name: str) -> bool:
    try:
        return not int(Path(f"/sys/class/net/{name}/flags").read_text(), 16) & 1
    except (OSError, ValueError):
        return True


# ----------------------------------------------------------------- loopback netns


def _unshare(flags: int) -> None:
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    if libc.unshare(flags) != 0:
        err = ctypes.get_errno()
        raise TransportError(f"unshare(0x{flags:x}) failed: {os.strerror(err)}")


def enter_loopback_netns() -> str:
    """Move this process into a private network namespace with only ``lo`` (if it is not
    in one already), bring lo up and route multicast to it; returns a notice.

    Must be called from the main thread; processes started afterwards inherit the
    namespace. Root unshares the network namespace alone; others also a user namespace.
    """
    notice = ""
    if interfaces() != ["lo"]:
        if threading.current_thread() is not threading.main_thread():
            raise TransportError("enter_loopback_netns must run in the main thread")
        uid, gid = os.geteuid(), os.getegid()
        if uid == 0:
            _unshare(CLONE_NEWNET)
        else:
            _unshare(CLONE_NEWUSER | CLONE_NEWNET)
            Path("/proc/self/setgroups").write_text("deny")
            Path("/proc/self/uid_map").write_text(f"0 {uid} 1")
            Path("/proc/self/gid_map").write_text(f"0 {gid} 1")
        if interfaces() != ["lo"]:
            raise TransportError(f"private namespace still has {interfaces()}")
        notice = "entered a private network namespace (only lo)"
    for args in (("link", "set", "lo", "up"), ("route", "replace", "224.0.0.0/4", "dev", "lo")):
        res = _ip(*args)
        if res.returncode:
            raise TransportError(f"ip {' '.join(args)} failed: {res.stderr.strip()}")
    return notice


def free_udp_port() -> int:
    """A UDP port nothing is bound to here (a fresh bus per harness run)."""
    for _ in range(50):
        port = random.randint(20000, 60000)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("", port))
            except OSError as exc:
                if exc.errno == errno.EADDRINUSE:
                    continue
                raise
            return port
    raise TransportError("no free UDP port found")


def loopback_settings(port: int) -> dict[str, object]:
    return {"interface": UDP_MULTICAST, "channel": LOOPBACK_GROUP, "port": port,
            "hop_limit": 0, "fd": False}


def multicast_selftest(settings: Mapping[str, object]) -> None:
    """Send one frame on the loopback bus and receive it back; TransportError if not."""
    kwargs = {k: v for k, v in settings.items() if k != "interface"}
    try:
        with can.Bus(interface=UDP_MULTICAST, ignore_config=True, **kwargs) as bus:
            bus.send(can.Message(arbitration_id=0x7FF, data=b"probe", is_extended_id=False))
            msg = bus.recv(2.0)
    except can.CanError as exc:
        raise TransportError(f"udp_multicast on lo does not work: {exc}") from exc
    if msg is None or bytes(msg.data) != b"probe":
        raise TransportError("udp_multicast on lo: the probe frame did not come back")


# ------------------------------------------------------------------ selection


@dataclass(frozen=True)
class BusSetup:
    """The transport a harness run uses: python-can settings for its config file."""

    kind: Literal["socketcan", "udp-loopback"]
    settings: dict[str, object]
    notice: str

    def describe(self) -> str:
        return f"{self.settings['interface']} {self.settings['channel']}"


def select_transport(kind: TransportKind = "auto", channel: str = "vcan0") -> BusSetup:
    """Pick and prepare the bus: vcan `channel`, or udp_multicast on lo in a private netns."""
    ok, reason = socketcan_status()
    if kind == "socketcan" or (kind == "auto" and ok):
        if not ok:
            raise TransportError(f"--transport socketcan: {reason}")
        try:
            notice = ensure_vcan(channel)
            return BusSetup("socketcan", {"interface": SOCKETCAN, "channel": channel,
                                          "fd": False}, notice)
        except TransportError as exc:
            if kind == "socketcan":
                raise
            reason = str(exc)
    if kind not in ("auto", "udp-loopback"):
        raise TransportError(f"unknown transport {kind!r}")
    netns = enter_loopback_netns()
    settings = loopback_settings(free_udp_port())
    multicast_selftest(settings)
    notice = ""
    if kind == "auto":
        notice = (f"no SocketCAN {channel} ({reason}); using udp_multicast on loopback in a "
                  "private network namespace")
    elif netns:
        notice = f"udp_multicast on loopback: {netns}"
    return BusSetup("udp-loopback", settings, notice)
