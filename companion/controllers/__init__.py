"""The paper's control laws and their adaptive variants, built by name.

``make_controller("inverse-dynamics" | "state-feedback", nominal, adaptive, **options)``
returns a :class:`companion.control.Controller`.
"""

from __future__ import annotations

from typing import Any

from companion.control import Controller
from companion.errors import CompanionError
from companion.vehicle import Vehicle

CONTROLLER_NAMES = ("inverse-dynamics", "state-feedback")


class ControllerConfigError(CompanionError, ValueError):
    """An unknown controller name or option."""


def make_controller(name: str, nominal: Vehicle, adaptive: bool, **options: Any) -> Controller:
    """Build a controller flying on the ``nominal`` belief.

    Args:
        name: "inverse-dynamics" (eq 9-13) or "state-feedback" (eq 14).
        nominal: the companion's vehicle belief (mass and inertia possibly wrong).
        adaptive: wrap it with on-line identification (eq 15-19), see :mod:`companion.adaptive`.
        **options: ``gains`` (the law's gains dataclass), and for the adaptive variant
            ``identifier`` (an :class:`~companion.identification.IdentifierConfig`),
            ``mass_only`` (identify mass only: the attitude path), ``redesign_threshold``.
    """
    from companion.controllers.inverse_dynamics import InverseDynamicsController

    gains = options.pop("gains", None)
    if name == "inverse-dynamics":
        inner: Any = InverseDynamicsController(nominal, gains)
    elif name == "state-feedback":
        from companion.controllers.state_feedback import StateFeedbackController

        inner = StateFeedbackController(nominal, gains)
    else:
        raise ControllerConfigError(
            f"unknown controller {name!r}; choose one of {', '.join(CONTROLLER_NAMES)}"
        )
    if not adaptive:
        if options:
            raise ControllerConfigError(f"options {sorted(options)} need adaptive=True")
        return inner
    from companion.adaptive import AdaptiveController

    try:
        return AdaptiveController(inner, nominal, **options)
    except TypeError as exc:
        raise ControllerConfigError(f"bad adaptive option: {exc}") from exc
