"""The axis configuration file (TOML, read with the standard library's tomllib): one servo
axis on a drive, for ``python -m controller run --config axis.toml``.

Sections: ``[bus]`` (interface, channel, bitrate), ``[drive]`` (profile, node id, EDS,
scaling), ``[controller]`` (task, compensator, rate, p.e., ``[controller.params]``
gains), ``[safety]`` (limits, timeouts). Every physical quantity is a string with its
unit ("5 N", "100 mm", "1 kHz", "350 ms"): a bare number where a unit belongs is an
error, and so is an unknown key, a wrong type or a unit of the wrong kind. Counts, ids
and dimensionless gains are plain numbers. Each key maps to a command-line option of
``controller run`` (`KEYS`); a flag given on the command line wins over the file.
"""

from __future__ import annotations

import itertools
import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.cli.errors import CliError

_LENGTH = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "nm": 1e-9, "cm": 1e-2}
_TIME = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}
_FORCE = {"N": 1.0, "mN": 1e-3, "kN": 1e3}


def _compound(pattern: str, scale: Callable[..., float], *tables: dict[str, float]
              ) -> dict[str, float]:
    """Every spelling of a compound unit from its parts' units, the SI one first:
    _compound("{}/{}", div, _FORCE, _LENGTH) -> {"N/m": 1, "N/mm": 1e3, ...}."""
    return {pattern.format(*names): scale(*(t[n] for t, n in zip(tables, names, strict=True)))
            for names in itertools.product(*tables)}


#: Units by dimension: name -> factor to SI (every unit of the dimension's parts).
UNITS: dict[str, dict[str, float]] = {
    "m": _LENGTH,
    "m/s": _compound("{}/{}", lambda x, t: x / t, _LENGTH, _TIME),
    "s": _TIME,
    "Hz": {"Hz": 1.0, "kHz": 1e3},
    "N": _FORCE,
    "mN m": {"mN m": 1.0, "N m": 1e3, "mNm": 1.0, "Nm": 1e3},
    "N/(N m)": {"N/(N m)": 1.0, "1/m": 1.0, "N/Nm": 1.0},
    "bit/s": {"bit/s": 1.0, "kbit/s": 1e3, "Mbit/s": 1e6},
    "N/m": _compound("{}/{}", lambda f, x: f / x, _FORCE, _LENGTH),
    "N s/m": _compound("{} {}/{}", lambda f, t, x: f * t / x, _FORCE, _TIME, _LENGTH),
    "N/(m s)": _compound("{}/({} {})", lambda f, x, t: f / (x * t), _FORCE, _LENGTH, _TIME),
    "kg": {"kg": 1.0, "g": 1e-3},
    "N/s": {"N/s": 1.0},
    "m/s^2": {"m/s^2": 1.0, "mm/s^2": 1e-3},
    "1/s": {"1/s": 1.0},
}
_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.+?)\s*$")


def quantity(text: object, dimension: str, where: str) -> float:
    """'100 mm' -> 0.1 for dimension 'm'; CliError naming `where` otherwise."""
    if isinstance(text, bool | int | float):
        raise CliError(f"{where} = {text!r}: missing unit (give it as \"{text} "
                       f"{dimension}\")")
    if not isinstance(text, str):
        raise CliError(f"{where}: expected a quantity such as \"1 {dimension}\", "
                       f"got {text!r}")
    m = _QUANTITY.match(text)
    if not m:
        raise CliError(f"{where} = {text!r}: expected a number and a unit, e.g. "
                       f"\"1 {dimension}\"")
    number, unit = float(m.group(1)), m.group(2)
    factors = UNITS[dimension]
    if unit not in factors:
        raise CliError(f"{where} = {text!r}: unit {unit!r} is not one of "
                       f"{', '.join(factors)}")
    value = number * factors[unit]
    if not math.isfinite(value):
        raise CliError(f"{where} = {text!r} is not finite")
    return value


@dataclass(frozen=True)
class Key:
    """One key of the file: the option it sets (argparse dest) and how to read it."""

    dest: str
    read: Callable[[object, str], object]


def _q(dimension: str) -> Callable[[object, str], object]:
    return lambda v, where: quantity(v, dimension, where)


def _typed(kind: type, label: str) -> Callable[[object, str], object]:
    def read(v: object, where: str) -> object:
        if kind is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if not isinstance(v, kind) or (kind is int and isinstance(v, bool)):
            raise CliError(f"{where}: expected {label}, got {v!r}")
        return v
    return read


_STR, _INT, _FLOAT, _BOOL = (_typed(str, "a string"), _typed(int, "an integer"),
                             _typed(float, "a number"), _typed(bool, "true or false"))


def _encoder(v: object, where: str) -> object:
    """The encoder's resolution (one increment, e.g. "0.1 um") as increments per metre."""
    size = quantity(v, "m", where)
    if not size > 0:
        raise CliError(f"{where} = {v!r}: one increment must be a length > 0")
    per = 1.0 / size
    if not (per >= 1 and abs(per - round(per)) < 1e-6):
        raise CliError(f"{where} = {v!r}: one increment must divide a metre into a whole "
                       f"number of increments (got {per:g} per metre)")
    return round(per)


def _rated(v: object, where: str) -> object:
    mnm = quantity(v, "mN m", where)
    if abs(mnm - round(mnm)) > 1e-9 or mnm < 1:
        raise CliError(f"{where} = {v!r}: 0x6076 holds whole mN m (>= 1 mN m)")
    return round(mnm)


def _pe(v: object, where: str) -> object:
    if not isinstance(v, list):
        raise CliError(f"{where}: expected a list of tones, e.g. "
                       "[{ amplitude = \"2 cm\", frequency = \"5 Hz\" }]")
    tones = []
    for i, tone in enumerate(v):
        w = f"{where}[{i}]"
        if not isinstance(tone, dict) or set(tone) - {"amplitude", "frequency", "phase_rad"} \
                or not {"amplitude", "frequency"} <= set(tone):
            raise CliError(f"{w}: expected {{ amplitude = \"2 cm\", frequency = \"5 Hz\" "
                           "[, phase_rad = 0.0] }")
        a = quantity(tone["amplitude"], "m", f"{w}.amplitude")
        f = quantity(tone["frequency"], "Hz", f"{w}.frequency")
        phase = _FLOAT(tone.get("phase_rad", 0.0), f"{w}.phase_rad")
        tones.append(f"{a!r}@{f!r}@{phase!r}")
    return tones


#: ControllerParams fields and their units (None: dimensionless, a plain number).
PARAM_UNITS: dict[str, str | None] = {
    "kp": "N/m", "kd": "N s/m", "ki": "N/(m s)", "mass": "kg", "b_hat": "N s/m", "alpha0_hat": "N",
    "alpha1_hat": "N", "v0": "m/s", "vc": "m/s", "detune": None, "force_limit": "N",
    "gamma": None, "gamma_b": None, "gamma_a0": None, "gamma_a1": None, "q1": None,
    "q2": None, "q3": None, "theta0_scale": None, "projection": None, "theta_min": None,
    "theta_max": None, "sigma_mod": None, "dead_zone": None, "observer_k": None,
    "observer_scale": None, "sigma0_hat": "N/m", "sigma1_hat": "N s/m",
}

KEYS: dict[str, dict[str, Key]] = {
    "bus": {"interface": Key("interface", _STR), "channel": Key("channel", _STR),
            "bitrate": Key("bitrate", lambda v, w: round(quantity(v, "bit/s", w)))},
    "drive": {"profile": Key("drive", _STR), "node_id": Key("node_id", _INT),
              "master_id": Key("master_id", _INT), "eds": Key("eds", _STR),
              "fault_reset": Key("fault_reset", _BOOL), "encoder": Key("encoder", _encoder),
              "rated_torque": Key("rated_torque", _rated),
              "force_per_torque": Key("force_per_torque", _q("N/(N m)"))},
    "controller": {"task": Key("task", _STR), "compensator": Key("controller", _STR),
                   "arith": Key("arith", _STR), "rate": Key("rate", _q("Hz")),
                   "duration": Key("duration", _q("s")), "pe": Key("pe", _pe)},
    "safety": {"force_limit": Key("force_limit", _q("N")), "x_min": Key("x_min", _q("m")),
               "x_max": Key("x_max", _q("m")), "v_max": Key("v_max", _q("m/s")),
               "stale_cycles": Key("stale_cycles", _INT),
               "drive_heartbeat": Key("drive_heartbeat", _q("s")),
               "drive_heartbeat_timeout": Key("drive_heartbeat_timeout", _q("s")),
               "master_heartbeat": Key("master_heartbeat", _q("s")),
               "master_heartbeat_timeout": Key("master_heartbeat_timeout", _q("s")),
               "rpdo_timeout_cycles": Key("rpdo_timeout_cycles", _INT),
               "torque_tolerance": Key("torque_tolerance", _q("N"))},
}
#: [plant]: the axis as identified (``identify`` writes it; ``hil --set plant.NAME=VALUE``
#: emulates it; ``run`` ignores it). None: a plain string.
PLANT_UNITS: dict[str, str | None] = {
    "m": "kg", "alpha0": "N", "alpha1": "N", "v0": "m/s", "b": "N s/m", "sigma0": "N/m",
    "sigma1": "N s/m", "vc": "m/s", "stribeck": None,
}
#: [identify]: the identification experiments' settings (`IdentifySettings`); None: a count.
IDENTIFY_UNITS: dict[str, str | None] = {
    "ramp_rate": "N/s", "v_detect": "m/s", "v_lo": "m/s", "v_hi": "m/s", "n_speeds": None,
    "accel": "m/s^2", "settle_distance": "m", "settle_time": "s", "measure_distance": "m",
    "measure_time": "s", "pulse_speed": "m/s", "mass_hz": "Hz", "mass_periods": None,
    "presliding_fraction": None, "presliding_periods": None, "loop_kv": None,
    "loop_wi": "1/s", "rest": "s",
}
#: Keys a unit suffix would make a known key ("force_limit_N"): a clearer error.
_SUFFIXED = re.compile(r"^(.+?)_(m|mm|s|ms|hz|n|mnm|m_per_s)$", re.IGNORECASE)


def _unknown(section: str, key: str, known: dict[str, Key] | dict[str, str | None]) -> str:
    m = _SUFFIXED.match(key)
    hint = ""
    if m and m.group(1) in known:
        hint = f" (write {m.group(1)} = \"<number> <unit>\": the unit goes in the value)"
    return (f"[{section}] {key}: unknown key{hint}; known: {', '.join(known)}")


def load_axis_config(path: str | Path) -> dict[str, Any]:
    """The file's values as ``controller run`` option values (argparse dests, SI units),
    plus ``params``: the controller.NAME=VALUE overrides. CliError on any problem, naming
    the file, section and key."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            doc = tomllib.load(fh)
    except OSError as exc:
        raise CliError(f"--config {path}: cannot read it: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise CliError(f"--config {path}: not valid TOML: {exc}") from None
    values: dict[str, Any] = {}
    for section, body in doc.items():
        if section in ("plant", "identify"):
            values[section] = _scoped(body, section, f"{path}: [{section}]")
            continue
        if section not in KEYS:
            raise CliError(f"{path}: unknown section [{section}]; known: "
                           f"{', '.join(f'[{s}]' for s in (*KEYS, 'plant', 'identify'))}")
        if not isinstance(body, dict):
            raise CliError(f"{path}: {section} must be a table [{section}]")
        for key, raw in body.items():
            where = f"{path}: [{section}] {key}"
            if section == "controller" and key == "params":
                values["params"] = _params(raw, f"{path}: [controller.params]")
                continue
            if key not in KEYS[section]:
                raise CliError(f"{path}: {_unknown(section, key, KEYS[section])}")
            spec = KEYS[section][key]
            values[spec.dest] = spec.read(raw, where)
            _check_choice(section, key, values[spec.dest], where)
    if "eds" in values:
        eds = Path(values["eds"])
        values["eds"] = str(eds if eds.is_absolute() else path.parent / eds)
    return values


def _scoped(body: object, section: str, where: str) -> list[str]:
    """[plant] / [identify] as ``SECTION.NAME=VALUE`` items (SI units)."""
    units = PLANT_UNITS if section == "plant" else IDENTIFY_UNITS
    if not isinstance(body, dict):
        raise CliError(f"{where} must be a table")
    items = []
    for key, raw in body.items():
        if key not in units:
            raise CliError(f"{where.split(': ')[0]}: {_unknown(section, key, units)}")
        unit = units[key]
        w = f"{where} {key}"
        if unit is not None:
            value: object = quantity(raw, unit, w)
        elif key == "stribeck":
            value = _STR(raw, w)
        elif key.endswith(("periods", "speeds")):
            value = _INT(raw, w)
        else:
            value = _FLOAT(raw, w)
        items.append(f"{section}.{key}={value}" if isinstance(value, str)
                     else f"{section}.{key}={value!r}")
    return items


def _check_choice(section: str, key: str, value: object, where: str) -> None:
    """[controller] task / compensator: one of the known names, the file named if not."""
    if section != "controller" or key not in ("task", "compensator"):
        return
    from controller.law.reference import TASKS
    from controller.law.registry import CONTROLLERS

    known = TASKS if key == "task" else CONTROLLERS
    if value not in known:
        raise CliError(f"{where} = {value!r}: unknown {key}; known: {', '.join(known)}")


def _params(body: object, where: str) -> list[str]:
    if not isinstance(body, dict):
        raise CliError(f"{where} must be a table")
    items = []
    for key, raw in body.items():
        if key not in PARAM_UNITS:
            unknown = _unknown("controller.params", key, PARAM_UNITS)
            raise CliError(f"{where.split(': ')[0]}: {unknown}")
        unit = PARAM_UNITS[key]
        w = f"{where} {key}"
        if unit is None:
            value: object = _BOOL(raw, w) if key == "projection" else _FLOAT(raw, w)
        else:
            value = quantity(raw, unit, w)
        items.append(f"controller.{key}={value!r}")
    return items
