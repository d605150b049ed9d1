"""The bus's command-line options, shared by every node's CLI (as python-can's can/cli.py):
``--interface --channel --bitrate --bus-config --bus-config-context --ignore-config``.

The engines (`controller.bus.transport`) take plain values; this module is the only place
of the bus layer that knows argparse.
"""

from __future__ import annotations

import argparse

import can

from controller.bus.transport import open_bus


def add_bus_arguments(p: argparse.ArgumentParser) -> None:
    """``--interface --channel --bitrate --bus-config --bus-config-context --ignore-config``."""
    g = p.add_argument_group("CAN bus (python-can)")
    g.add_argument("--interface", help="python-can interface, e.g. socketcan, udp_multicast")
    g.add_argument("--channel", help="channel, e.g. vcan0 or can0")
    g.add_argument("--bitrate", type=int, help="bit rate [bit/s] (interfaces that set it)")
    g.add_argument("--bus-config", metavar="FILE",
                   help="python-can config file (INI, section [default] or "
                        "--bus-config-context)")
    g.add_argument("--bus-config-context", metavar="SECTION", help="its section")
    g.add_argument("--ignore-config", action="store_true",
                   help="ignore python-can's default config sources (~/can.conf, CAN_* env)")


def bus_from_args(args: argparse.Namespace, rcvbuf: int | None = None) -> can.BusABC:
    return open_bus(rcvbuf=rcvbuf, interface=args.interface, channel=args.channel,
                    bitrate=args.bitrate, config=args.bus_config,
                    context=args.bus_config_context,
                    ignore_config=args.ignore_config)
