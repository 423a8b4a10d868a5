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
        Rms size of the slowly varying centroid bias the fit cannot see, px; it enters the
        covariance (see :func:`annotate.fit.covariance`). 0.3 px is what the simulator's
        shaded, blurred ball showed with the soft mask's moments: per frame the centroid was
        0.42 px rms from the truth on 1080p footage, of which 0.25 px was left in the fit's
        residuals and the rest absorbed by it. With the fitted image model
        (:mod:`annotate.ballfit`) the same split gives 0.22 and 0.14 px, so 0.17 px; with
        0.17 px the video-only bounce times were within 2 sigma for 92 % of the benchmark's
        bounces (85 % with each contact's allowance at its measured 0.15 px too) while x and
        y stayed at 100 %: these patterns do not say where the times' errors come from
        better than 0.3 px does, so 0.3 stays (the pipeline's own default is 0.3 as well).
    local_bias_px : float
        Rms size of each bounce's own centroid bias, px, over the frames low over the floor
        nearest to it, independent from bounce to bounce (:func:`annotate.fit.covariance`);
        0.25 px: measured on the simulated 1080p footage (``bench_annotate.py --residuals``)
        with the soft mask's moments; with the fitted image model (:mod:`annotate.ballfit`)
        the hd footage shows 0.14 px, but the rolling-shutter 60 fps action camera then had
        87 % of its video-only bounce times within 2 sigma (93 % at 0.25 px), so 0.25 stays.
    """

    ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M
    g: float = G_STANDARD
    exposure_s: float = 0.0
    exposure_samples: int = 3
    fit_drag: bool = True
    drag_per_m: float = 0.0
    min_bounce_height_m: float = 0.04
    min_removal_chi2: float = 60.0
    detector_bias_px: float = 0.3
    local_bias_px: float = 0.25
    radius_bias: float = 0.0
    local_radius_bias: float = 0.0

    @property
    def contact_height_m(self) -> float:
        """Height of the ball's centre at contact, D/2."""
        return self.ball_diameter_m / 2
