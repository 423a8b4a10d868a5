"""The settings of the bounce fit (one frozen config, passed down: STYLE.md 4)."""

from __future__ import annotations

from dataclasses import dataclass, replace

from hitme.ballistics import DEFAULT_BALL_DIAMETER_M, G_STANDARD

ALLOWANCES = ("detector_bias_px", "lit_bias_px", "trail_bias_px", "saturation_bias_px",
              "lit_scatter_px", "steady_lit_scatter_px", "across_lit_bias_px",
              "height_bias_px", "local_bias_px", "radius_bias", "local_radius_bias",
              "detection_lag_s", "common_lag_s")
"""The fields of :class:`FitConfig` that are detection-bias allowances (GUM type B), in one
list: :meth:`FitConfig.without_allowances` sets them all to 0 (a test holds that no bias
pattern and no delay term is left then: a new allowance belongs here)."""


def check_exposure_samples(count: int) -> int:
    """``count`` instants over an exposure, checked: odd and positive, so that Simpson's rule
    takes them and the middle one is the frame's time
    (:func:`annotate.trajectory.exposure_weights`).

    Raises
    ------
    ValueError
        An even or non-positive count.
    """
    if count < 1 or count % 2 == 0:
        raise ValueError(f"exposure_samples must be odd and positive, got {count}")
    return count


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
        Instants over the exposure at which the image is averaged: odd, the middle one the
        frame's time (:func:`annotate.trajectory.image_over_exposure`).
    fit_drag : bool
        Fit the drag constant kappa per throw (else kappa = ``drag_per_m``).
    drag_per_m : float
    min_bounce_height_m : float
        A bounce must be flanked by flight rising at least this much (initial detection).
    min_removal_chi2 : float
        A bounce whose removal (merging its two flights) raises chi^2 by less is spurious;
        an inserted one must lower it by more.
    detector_bias_px, lit_bias_px, trail_bias_px, saturation_bias_px, lit_scatter_px,
    steady_lit_scatter_px, across_lit_bias_px, height_bias_px, local_bias_px, radius_bias,
    local_radius_bias, detection_lag_s : float
        The detection biases the fit cannot see (:func:`annotate.fit.bias_patterns`), GUM
        type B allowances, each measured on the simulated benchmark footage against the
        exact image of the ball (``benchmarks/detection_truth.py``, through
        :meth:`hitme.camera.CameraModel.sphere_image`, the outline through the full lens
        model since erratum 19: against the distorted ideal ellipse before it, the lens's
        error was measured as detection bias too; per throw or per contact, the rms of the
        estimates less their own noise; hd, phone, phoneglobal, actioncam and actioncamglobal,
        10 seeds each, hd and phone under a light turned 90 degrees about the vertical, 4
        seeds each, and the near-overhead wide-lens scenes of ``bench_selfcal.py``, 10
        seeds; the table in docs/annotate.md, Error bars):
        the centre's pull constant over a throw lies along the ball's lit side in the image
        (:meth:`annotate.throws.Track.lit_direction`, the session's mean shading gradient):
        turning the light turns it (on phone from +0.17 px mean in v to +0.32 in u and -0.34
        in v). Its size is :func:`annotate.allowances.lit_allowance`, the rms of three pulls
        and of what they leave, their sizes the least squares over the per-throw constants of
        the eight scenes pooled (212 throws: ``python benchmarks/detection_truth.py`` over the
        benchmarks' ``--lit-table``): ``lit_bias_px``, the shaded ball's own pull toward its
        lit side, 0.15 px (0.145 +- 0.016); ``trail_bias_px``, the codec's trailing along the
        throw's image motion, 0.14 px (0.146 +- 0.018; across the lit side 0.137);
        ``saturation_bias_px``, per unit of the throw's saturated share
        (``BallObservation.saturated``: a brightened camera clips the lit side), 0.85 px
        (+- 0.07); ``lit_scatter_px``, what they leave per throw under flicker or exposure
        steps, 0.21 px (the largest: 0.17-0.21 on the four presets);
        ``steady_lit_scatter_px``, the same under steady light at a fixed exposure
        (``steady_light``, set by the pipeline from :class:`annotate.flicker.Flicker`), 0.16
        px (measured 0.09-0.13 on hd, its turned light and the near-overhead scenes; with the
        default at 0.13, ``bench_selfcal.py --seeds 1-10``, the near-overhead scenes' σ_y
        without a camera file had rms z 1.22, 90.0 % within 2 sigma, at 0.16 1.16 and 91.1 %).
        A single 0.36 px (the largest measured but one) stood for all of them before they were
        told apart: hd's pull, 0.16 px, is small because the benchmark's light falls on the
        ball's leading side, where the trailing takes back what the shading gives (turned 90
        degrees onto the trailing side, 0.36);
        ``across_lit_bias_px``, px across it: 0.18, the largest (0.11-0.15 on the five
        scenes and under the turned light, 0.18 on the near-overhead scenes, where 0.14 had
        left their σ_x rms z at 1.15);
        ``detector_bias_px``, px in u and in v for a track without shading gradients (the
        moments alone, older callers): 0.32, the largest per-axis size under the benchmark's
        light but one (0.12-0.15 in u, 0.16-0.34 in v);
        ``height_bias_px``, px, growing with height: 0.11 (0.06-0.14, rms over the scenes
        and axes); ``local_bias_px``, px, each contact's
        own over its frames below ``LOCAL_BIAS_HEIGHT_M``, about its throw's fit: 0.18
        (0.09-0.18, the largest, measured on frames less than 0.25 m above the floor; on the
        fit's own window, 0.25 m above the contact height, 0.07-0.16: a margin kept; at the
        rms, 0.12, consecutive bounces' time differences on hd were within 2 sigma for 85 %);
        ``radius_bias``, a fraction of the radius growing with height (a constant fraction is
        the fit's rho): 0.45 % (0.21-0.78 %, rms; 0.68 % when the lens's own error was part of
        it, 0.80 % of it on the action camera); ``local_radius_bias``, each contact's own:
        1.08 % (the largest on the floor's window before erratum 19, 0.72-1.08 %; on the
        fit's window 0.46-0.62 % now, 0.62-0.89 % then: kept);
        ``detection_lag_s``, s, the detections trailing the ball along its
        image motion (0.39-0.78 ms per throw, rms), as it reaches each bounce time, on its own
        (:func:`annotate.fit.lag_covariance`: a throw's bounce-time errors are uncorrelated):
        0.52 ms, the per-bounce allowance that makes the video-only times' rms z 1 on the
        worst scenes but one (``bench_annotate.delay_allowances``, printed by bench_annotate.py
        and bench_rolling_shutter.py: actioncam 0.56, actioncamglobal 0.52, hd 0.43,
        phoneglobal 0.38, phone 0.30 ms). The trailing follows the video's compression (hd
        with the benchmark's ``--crf``: per throw -0.16 ms at CRF 10 and 0.58 at CRF 30, seeds
        1-4, against 0.35 at the presets' 23; the per-bounce value for rms z 1 0.00 and 0.42
        ms against 0.46; measured before erratum 19): sized at CRF 23, it covers CRF 30 and is
        cautious on footage compressed gently.
    steady_light : bool
        No flicker and no exposure step in the footage (``Flicker.steady``): the lit side's
        allowance takes ``steady_lit_scatter_px`` (:func:`annotate.allowances.lit_allowance`).
    common_lag_s : float
        The part of the delay every bounce of the session shares, s: 0.20 ms. The video
        bounce times come out late on average on every benchmark scene, by 0.17 +- 0.05 ms
        pooled (the same benchmark line, 3-sigma outliers left out: hd 0.11, phone 0.15,
        phoneglobal 0.28, actioncam 0.21, actioncamglobal 0.13 ms; over seeds 1-30, the
        twins 1-20: 0.12 pooled, hd 0.06, phone 0.10, actioncam 0.18, phoneglobal 0.16,
        actioncamglobal 0.12, the near-overhead scenes 0.18; the sessions' median errors,
        what an audio offset carries, +0.14 pooled). It is sized above them because the
        delay follows the codec (``detection_lag_s``) and the benchmark has one. It is inside
        ``detection_lag_s`` for each bounce alone; what it adds is that it does not average
        out of anything fitted to all of them: the audio offset carries it into every refined
        time (:meth:`annotate.throwfits.Timed.shared_time_errors`).
    """

    ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M
    g: float = G_STANDARD
    exposure_s: float = 0.0
    exposure_samples: int = 3
    fit_drag: bool = True
    drag_per_m: float = 0.0
    min_bounce_height_m: float = 0.04
    min_removal_chi2: float = 60.0
    detector_bias_px: float = 0.32
    lit_bias_px: float = 0.15
    trail_bias_px: float = 0.14
    saturation_bias_px: float = 0.85
    lit_scatter_px: float = 0.21
    steady_lit_scatter_px: float = 0.16
    steady_light: bool = False
    across_lit_bias_px: float = 0.18
    height_bias_px: float = 0.11
    local_bias_px: float = 0.18
    radius_bias: float = 0.0045
    local_radius_bias: float = 0.0108
    detection_lag_s: float = 0.52e-3
    common_lag_s: float = 0.20e-3

    def __post_init__(self) -> None:
        check_exposure_samples(self.exposure_samples)

    def without_allowances(self) -> FitConfig:
        """The same settings with no detection-bias allowance (every field of ``ALLOWANCES``
        0): the covariance of white detection noise alone (what a Monte-Carlo check of the
        fit compares with)."""
        return replace(self, **dict.fromkeys(ALLOWANCES, 0.0))

    @property
    def contact_height_m(self) -> float:
        """Height of the ball's centre at contact, D/2."""
        return self.ball_diameter_m / 2
