"""The settings of the bounce fit (one frozen config, passed down: STYLE.md 4)."""

from __future__ import annotations

from dataclasses import dataclass

from hitme.ballistics import DEFAULT_BALL_DIAMETER_M, G_STANDARD


@dataclass(frozen=True)
class FitConfig:
    """Settings of the bounce fit.

    Attributes
    ----------
    ball_diameter_m : float
        Ball diameter D (docs/paper-errata.md, erratum 4: a parameter, default 0.17 m); the centre is
        D/2 above the floor at contact.
    g : float
        Gravity, m/s^2.
    exposure_s : float
        Exposure time; each frame's time is the middle of its exposure.
    exposure_samples : int
        Instants over the exposure at which the image is averaged.
    fit_drag : bool
        Fit the drag constant kappa per throw (else kappa = ``drag_per_m``).
    drag_per_m : float
    min_bounce_height_m : float
        A bounce must be flanked by flight rising at least this much (initial detection).
    min_removal_chi2 : float
        A bounce whose removal (merging its two flights) raises chi^2 by less is spurious;
        an inserted one must lower it by more.
    detector_bias_px : float
        Rms size of the slowly varying centroid bias the fit cannot see, px, in u and in v,
        constant and growing with height over the throw (:func:`annotate.fit.bias_patterns`).
        GUM type B, measured on the simulated 1080p footage against the exact image of the
        ball (``benchmarks/detection_truth.py``, ``bench_annotate.py --seeds 1-10 --residuals``,
        50 throws): the per-throw coefficients of the two shapes in the detections' errors
        have rms 0.12 / 0.14 px (constant, u / v) and 0.14 / 0.07 px (height) less their own
        noise; 0.12 px is the rms of the four.
    local_bias_px : float
        Rms size of each bounce's own centroid bias, px, over the frames low over the floor
        nearest to it, independent from bounce to bounce: measured the same way, the mean
        error of each contact's frames below 0.25 m about its throw's constant + height fit,
        0.10 / 0.10 px (u / v, 150 contacts) less their own noise.
    radius_bias : float
        Rms size of the radius's bias growing with height, as a fraction of the radius (a
        constant fraction is the fit's rho): 0.6 %, measured the same way.
    local_radius_bias : float
        Rms size of each contact's own radius bias, as a fraction: 0.7 %, measured the same
        way.
    detection_lag_s : float
        Rms delay of the detections, s: the detected centre trails the exact image of the
        ball along its image motion (the detections' error along the motion over the image
        speed, fitted per throw: mean 0.34 ms, sd 0.28 ms, rms less noise 0.43 ms over the 50
        throws). It moves every bounce time of a throw alike and x, y not at all.
    """

    ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M
    g: float = G_STANDARD
    exposure_s: float = 0.0
    exposure_samples: int = 3
    fit_drag: bool = True
    drag_per_m: float = 0.0
    min_bounce_height_m: float = 0.04
    min_removal_chi2: float = 60.0
    detector_bias_px: float = 0.12
    local_bias_px: float = 0.10
    radius_bias: float = 0.006
    local_radius_bias: float = 0.007
    detection_lag_s: float = 0.43e-3

    @property
    def contact_height_m(self) -> float:
        """Height of the ball's centre at contact, D/2."""
        return self.ball_diameter_m / 2
