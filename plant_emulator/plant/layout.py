"""The layouts the compiled ROS3P stepper shares with Python, in one place: the order of a
packed parameter set and the rows of the batched state. `gen_layout.py` writes them into
`ros3p_layout.h` for the C side (`make lint` checks that header is up to date)."""

from __future__ import annotations

#: One packed parameter set, in order: (name, meaning). Flags are 0.0 / 1.0.
PARAMS: tuple[tuple[str, str], ...] = (
    ("m", "mass [kg]"),
    ("alpha0", "Coulomb level of g(v) [N] (eq. 2.4)"),
    ("alpha1", "Stribeck level of g(v) [N] (eq. 2.4)"),
    ("v0", "Stribeck velocity [m/s]"),
    ("b", "viscous coefficient [N s/m]"),
    ("sigma0", "bristle stiffness [N/m]"),
    ("sigma1", "bristle damping [N s/m]"),
    ("vc", "h(v) floor [m/s] (eq. 2.4)"),
    ("lugre", "flag: h(v) = |v| (original LuGre) instead of max(|v|, vc)"),
    ("lorentz", "flag: Stribeck shape 1 / (1 + r^2) (eq. 2.16) instead of exp(-r^2)"),
    ("a1amp", "amplitude of alpha1(t) [N] (chapter 5.3)"),
    ("a1w", "angular frequency of alpha1(t) [rad/s]"),
    ("wa", "actuator corner frequency [rad/s]; 0: no actuator lag"),
    ("rtol", "relative tolerance of the error control"),
    ("atol_x", "absolute tolerance of x [m]"),
    ("atol_v", "absolute tolerance of v [m/s]"),
    ("atol_z", "absolute tolerance of z [m]"),
    ("atol_ua", "absolute tolerance of ua [N]"),
)
PARAM_NAMES: tuple[str, ...] = tuple(name for name, _ in PARAMS)

#: Rows of the batched state array (N columns each); the one-scenario stepper's y is the
#: first four.
STATE_ROWS: tuple[tuple[str, str], ...] = (
    ("x", "position [m]"),
    ("v", "velocity [m/s]"),
    ("z", "bristle deflection [m]"),
    ("ua", "actuator output [N] (the command without actuator lag)"),
    ("h", "step-size proposal carried to the next period [s] (0: none yet)"),
)
STATE_NAMES: tuple[str, ...] = tuple(name for name, _ in STATE_ROWS)


def pack(**values: float) -> tuple[float, ...]:
    """The parameter set `values` (one keyword per name of PARAMS) in the packed order."""
    missing = [n for n in PARAM_NAMES if n not in values]
    unknown = [n for n in values if n not in PARAM_NAMES]
    if missing or unknown:
        raise ValueError(f"packed plant parameters: missing {missing}, unknown {unknown}")
    return tuple(float(values[n]) for n in PARAM_NAMES)
