r"""When the robot decides (paper §2).

The decision algorithm "is triggered when two conditions are true: the Kalman filter has been
fed with at least four measurements and the ball is going to go inside a sphere of radius r
within t seconds" — r the *fear factor*, t the *reaction time*. The second condition is
:math:`\min_{0 \le s \le t} \|\vec p(s)\| \le r`, evaluated exactly with the closest point of
the parabola over the horizon :math:`[0, t]` (:func:`avoid.decisions.optimal.closest_point`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from avoid.decisions.optimal import closest_point
from avoid.errors import ParameterError
from hitme.ballistics import G_STANDARD

MIN_MEASUREMENTS = 4
"""The paper's minimum number of Kalman-filter measurements before a decision."""


@dataclass(frozen=True)
class TriggerConfig:
    """The trigger's parameters.

    Attributes
    ----------
    fear_radius_m : float
        r, the radius of the sphere around the robot (> 0).
    reaction_time_s : float
        t, the look-ahead horizon (> 0).
    min_measurements : int
        Measurements the filter needs before a decision (4 in §2).
    g : float
        Gravity, m/s^2.
    """

    fear_radius_m: float = 0.5
    reaction_time_s: float = 0.5
    min_measurements: int = MIN_MEASUREMENTS
    g: float = G_STANDARD

    def __post_init__(self) -> None:
        for name in ("fear_radius_m", "reaction_time_s", "g"):
            x = float(getattr(self, name))
            if not (math.isfinite(x) and x > 0):
                raise ParameterError(f"{name} must be a finite number > 0, got {x}")
        if int(self.min_measurements) < 1:
            raise ParameterError(f"min_measurements must be >= 1, got {self.min_measurements}")


def should_trigger(
    position_m: ArrayLike,
    velocity_mps: ArrayLike,
    n_measurements: ArrayLike,
    config: TriggerConfig | None = None,
) -> NDArray[np.bool_]:
    """Whether each state triggers a decision.

    Parameters
    ----------
    position_m, velocity_mps : array_like, shape (N, 3) or (3,)
        Ball states in frame P, robot at the origin.
    n_measurements : int or array_like, shape (N,)
        Measurements the filter has had for each state.
    config : TriggerConfig, optional

    Returns
    -------
    ndarray of bool, shape (N,)

    Examples
    --------
    A ball 2 m ahead flying at the robot at 5 m/s enters the 0.5 m sphere after about 0.3 s:

    >>> should_trigger([0.0, 2.0, 0.5], [0.0, -5.0, 1.5], 4).tolist()
    [True]
    >>> should_trigger([0.0, 2.0, 0.5], [0.0, -5.0, 1.5], 3).tolist()   # too few measurements
    [False]
    >>> should_trigger([0.0, 2.0, 0.5], [0.0, 5.0, 1.5], 10).tolist()   # flying away
    [False]
    """
    cfg = TriggerConfig() if config is None else config
    cp = closest_point(position_m, velocity_mps, cfg.g, t_max_s=cfg.reaction_time_s)
    try:
        n = np.broadcast_to(np.asarray(n_measurements), cp.t_s.shape)
    except ValueError:
        raise ParameterError(
            f"n_measurements must be one number or one per state ({cp.t_s.shape[0]}), "
            f"got shape {np.shape(n_measurements)}") from None
    if not np.issubdtype(n.dtype, np.integer):
        raise ParameterError(f"n_measurements must be whole numbers, got dtype {n.dtype}")
    return (n >= cfg.min_measurements) & (cp.distance_m <= cfg.fear_radius_m)
