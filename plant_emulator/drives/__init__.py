"""The plant as a drive on a CAN bus: one module (or package) per drive profile.

`PROFILES` names the module of each; its ``EMULATOR_PROFILE`` turns the emulator's
options into the node (``python -m plant_emulator --drive NAME``), so the command line
holds no branch on the profile. A new profile is one module here with a node and an
``EMULATOR_PROFILE``, and its line in `PROFILES` and `ONLY_OPTIONS`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any, NoReturn, Protocol

import can

from controller.runtime.process import NodeLoop
from plant_emulator.plant.params import PlantParams


class EmulatorProfile(Protocol):
    """How ``python -m plant_emulator`` sets one drive profile up."""

    name: str

    def config(self, args: Any, plant: Callable[[], PlantParams],
               usage: Callable[[str], NoReturn]) -> Any:
        """The node's configuration from the options (argparse dest names; `plant`: the
        plant with the --set overrides, `usage`: a usage error); ValueError if bad."""

    def node(self, cfg: Any) -> Callable[[can.BusABC], NodeLoop]:
        """The node on a bus, once the configuration is valid (ValueError if the profile
        cannot run, e.g. an EDS that lacks an object)."""


#: Drive profile -> the module holding its node and ``EMULATOR_PROFILE`` (imported on use).
PROFILES = {"friction-hil": "plant_emulator.drives.own",
            "cia402": "plant_emulator.drives.cia402.node"}
DEFAULT_PROFILE = "friction-hil"
#: Profile -> the emulator's options only it takes (argparse dest -> flag); the others
#: refuse them (their defaults are the profile's: `EmulatorProfile.config`).
ONLY_OPTIONS = {"friction-hil": {"rate": "--rate", "cmd_timeout_cycles": "--cmd-timeout-cycles",
                                 "spin_us": "--spin-us", "start_delay": "--start-delay"},
                "cia402": {"node_id": "--node-id", "eds": "--eds", "idle_exit": "--idle-exit",
                           "exit_on_session_end": "--exit-on-session-end"}}


def emulator_profile(name: str) -> EmulatorProfile:
    """The profile called `name` (KeyError if none is)."""
    return importlib.import_module(PROFILES[name]).EMULATOR_PROFILE
