"""The simulated vehicle's physics: a rigid body with four lagging rotors, drag and ground.

The package: :mod:`~sitl.plant.plant` (:class:`Plant`, which composes the rest, and
:class:`PlantState`), :mod:`~sitl.plant.integrator` (the fused loop that steps it), :mod:`~sitl.plant.rigid_body` (principal axes, Euler's
equations' constants, attitude matrices), :mod:`~sitl.plant.rotors` (command to rotor speed
through the thrust curves, torque coefficients, hover allocation) and :mod:`~sitl.plant.drag`
(eq 8); the public names are importable from ``sitl.plant``.
"""

from sitl.errors import PlantError
from sitl.plant.integrator import SMALL_ANGLE_SQ
from sitl.plant.plant import (
    DEFAULT_PHYSICS_RATE_HZ,
    MAX_PHYSICS_RATE_HZ,
    WIND_UPDATE_PERIOD_S,
    Plant,
    PlantState,
)

__all__ = [
    "DEFAULT_PHYSICS_RATE_HZ",
    "MAX_PHYSICS_RATE_HZ",
    "SMALL_ANGLE_SQ",
    "WIND_UPDATE_PERIOD_S",
    "Plant",
    "PlantError",
    "PlantState",
]
