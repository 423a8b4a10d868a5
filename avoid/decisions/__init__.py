"""The two decision methods of paper §2: 'optimal' (§2.1) and parallelepipedic robot (§2.2).

Both take ball states ``(N, 3)`` (position, velocity; frame P, robot at the origin) and return
unit directions ``(N, 3)`` for the robot.
"""

from avoid.decisions.optimal import (
    ClosestPoint,
    closest_point,
    closest_point_gradient_descent,
    decide_optimal,
    optimal_direction,
)
from avoid.decisions.parallelepiped import (
    READINGS,
    Reading,
    decide_parallelepiped,
    first_position_values,
    weight,
)

__all__ = [
    "READINGS",
    "ClosestPoint",
    "Reading",
    "closest_point",
    "closest_point_gradient_descent",
    "decide_optimal",
    "decide_parallelepiped",
    "first_position_values",
    "optimal_direction",
    "weight",
]
