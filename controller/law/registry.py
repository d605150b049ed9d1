"""The float compensators by name: factory(params, dt) behind the `Controller` protocol.

The thesis' controllers (chapter 2.3.2 and 3): PID alone (a), the fixed static-friction
compensator (b), the adaptive compensator (eq. 3.10) and the internal-state observer
compensator (c). Their fixed-point twins are registered in `controller.fixed.registry`.
"""

from __future__ import annotations

from collections.abc import Callable

from controller.law.adaptive import AdaptiveCompensator
from controller.law.base import Controller
from controller.law.observer import ObserverCompensator
from controller.law.params import ControllerParams
from controller.law.pid import PID
from controller.law.static import StaticCompensator

#: Controllers by CLI name: factory(params, dt).
CONTROLLERS: dict[str, Callable[[ControllerParams, float], Controller]] = {
    "pid": PID,
    "static": StaticCompensator,
    "adaptive": AdaptiveCompensator,
    "observer": ObserverCompensator,
}
