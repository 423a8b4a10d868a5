"""The scene presets: ``small``, ``paper``, ``hd``, ``phone``, ``actioncam`` and ``fisheye``
(docs/simulate.md)."""

from __future__ import annotations

import dataclasses

from simulate.config import (
    PRESETS,
    AudioConfig,
    BallConfig,
    GridConfig,
    LayingConfig,
    OverheadConfig,
    SceneConfig,
    ThrowsConfig,
    WebcamConfig,
)
from simulate.errors import ConfigError


def preset(name: str) -> SceneConfig:
    """The named preset (``small``, ``paper``, ``hd``, ``phone`` or ``actioncam``).

    small
        640x480 overhead and webcam at 30 fps, a 3 m grid of 30 cells with 0.2 m tags,
        3 throws, light noise; drag-free. Renders in a few seconds.
    paper
        The paper's set-up (§3.3, §4): a 4 m grid of 40 cells, 1280x720 overhead at 30 fps
        straight down with mild distortion, a 640x480 laptop webcam on the floor, 5 throws.
    hd
        The annotation accuracy target: 1920x1080 at 30 fps, tilted near-overhead view with
        radial and tangential distortion, motion blur, sensor noise, a lighting gradient,
        H.264 compression, timing jitter and dropped frames, air drag, impact audio, the
        thrower holding the ball for the first frames.
    phone, actioncam
        The hd scene through a rolling-shutter phone or action camera under flickering light
        with auto-exposure steps (:func:`_lab_camera_preset`).
    fisheye
        The hd scene through a ~150 deg action-camera fisheye lens hung 3 m up
        (:data:`ACTIONCAM_FISHEYE`).

    Examples
    --------
    >>> preset("small").overhead.width, preset("hd").overhead.width
    (640, 1920)
    """
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r} (choose from {', '.join(PRESETS)})")
    if name in ("phone", "actioncam"):
        return _lab_camera_preset(name)
    if name == "fisheye":
        return _fisheye()
    return {"small": _small, "paper": _paper, "hd": _hd}[name]()


def _small() -> SceneConfig:
    """640x480 at 30 fps, light noise, drag-free."""
    return SceneConfig(
        preset="small",
        overhead=OverheadConfig(noise_sigma=1.5, exposure_s=1 / 120, blur_samples=3,
                                lighting_gradient=0.08, vignetting=0.1,
                                distortion=(-0.05, 0.01, 0.0, 0.0, 0.0)),
        webcam=WebcamConfig(noise_sigma=2.0, exposure_s=1 / 120, blur_samples=3,
                            distortion=(-0.08, 0.02, 0.0, 0.0, 0.0)),
        audio=AudioConfig(enabled=True),
    )


def _paper() -> SceneConfig:
    """The paper's set-up (§3.3, §4)."""
    return SceneConfig(
        preset="paper",
        grid=GridConfig(size_m=4.0, cells=40, tag_size_m=0.2, tag_every=5),
        throws=ThrowsConfig(count=5, ranges_m=((1.0, 1.5), (1.5, 2.5), (2.5, 3.5)),
                            release_height_m=(1.0, 1.4)),
        overhead=OverheadConfig(width=1280, height=720, focal_px=720.0,
                                position_m=(2.0, 2.0, 4.6), look_at_m=(2.0, 2.0, 0.0),
                                distortion=(-0.06, 0.015, 0.0, 0.0, 0.0),
                                noise_sigma=2.0, exposure_s=1 / 100, blur_samples=5,
                                lighting_gradient=0.1, vignetting=0.15),
        webcam=WebcamConfig(height_m=0.25, pitch_deg=5.0, noise_sigma=3.0,
                            exposure_s=1 / 60, blur_samples=5,
                            distortion=(-0.1, 0.03, 0.0, 0.0, 0.0)),
        audio=AudioConfig(enabled=True),
    )


def _hd() -> SceneConfig:
    """The annotation accuracy target: 1920x1080, every nuisance of real footage."""
    return SceneConfig(
        preset="hd",
        grid=GridConfig(size_m=4.0, cells=40, tag_size_m=0.16, tag_every=5),
        ball=BallConfig(drag_coefficient=0.47),
        throws=ThrowsConfig(count=5, ranges_m=((1.0, 1.5), (1.5, 2.5), (2.5, 3.5)),
                            release_height_m=(1.0, 1.4), hold_s=0.3),
        overhead=OverheadConfig(width=1920, height=1080, focal_px=1150.0,
                                position_m=(2.0, 0.9, 4.8), look_at_m=(2.0, 2.05, 0.0),
                                roll_deg=2.0, principal_offset_px=(6.0, -4.0),
                                distortion=(-0.12, 0.04, 0.0008, -0.0006, 0.0),
                                noise_sigma=3.0, shot_noise=0.02, exposure_s=1 / 60,
                                blur_samples=7, lighting_gradient=0.15, vignetting=0.2,
                                jitter_s=0.002, drop_probability=0.01, crf=23),
        webcam=WebcamConfig(height_m=0.25, pitch_deg=5.0, noise_sigma=3.0,
                            shot_noise=0.02, exposure_s=1 / 60, blur_samples=5,
                            distortion=(-0.1, 0.03, 0.0005, 0.0005, 0.0),
                            jitter_s=0.003, drop_probability=0.01, clock_offset_s=0.0),
        audio=AudioConfig(enabled=True),
    )


def _lab_camera_preset(name: str) -> SceneConfig:
    """``phone`` and ``actioncam``: the hd scene filmed as labs film it (docs/simulate.md).

    phone
        1080p at 30 fps, rolling shutter 28 ms (1080p phones measured at 26-33 ms: Oth et al.
        2013, Table 3; Thalin's Deshaker list), 4 ms exposure under 100 Hz light of 10 %
        depth, three auto-exposure steps, more noise (a short exposure needs gain).
    actioncam
        1080p at 60 fps, rolling shutter 15 ms (GoPro Hero3+ Black at 1080p60: 14.8 ms,
        Deshaker list), 2 ms exposure under 120 Hz light of 10 % depth, a wider lens, two
        auto-exposure steps.
    """
    hd = _hd()
    o = hd.overhead
    if name == "phone":
        cam = dataclasses.replace(o, readout_s=0.028, exposure_s=0.004, blur_samples=3,
                                  flicker_hz=100.0, flicker_depth=0.10, ae_steps=3,
                                  noise_sigma=4.0, shot_noise=0.03)
    else:
        cam = dataclasses.replace(o, fps=60.0, readout_s=0.015, exposure_s=0.002,
                                  blur_samples=2, flicker_hz=120.0, flicker_depth=0.10,
                                  ae_steps=2, focal_px=1050.0, jitter_s=0.001,
                                  distortion=(-0.18, 0.05, 0.0008, -0.0006, 0.0))
    return dataclasses.replace(hd, preset=name, overhead=cam)


ACTIONCAM_FISHEYE = (752.0, (0.101, -0.0049, -0.0226, 0.0093))
"""A ~150 deg action camera's lens at 1920x1080: ``(f px, (k1, k2, k3, k4))`` of OpenCV's
fisheye model, fitted (to 0.1 px) to GoPro's own published lens curve, the off-axis angle
``83.90432 r - 18.26919 r^3 + 15.51541 r^5 - 6.51824 r^7`` degrees at the normalised sensor
radius r (D. Newman, "GoPro Virtual Lens", CineForm blog, July 2019), with r = 1 at the
image's corner: 149 deg diagonally, 133 x 79 deg across (docs/simulate.md)."""


def _fisheye() -> SceneConfig:
    """The hd scene through :data:`ACTIONCAM_FISHEYE`, lower (3 m) so the grid fills the view."""
    hd = _hd()
    f, k = ACTIONCAM_FISHEYE
    cam = dataclasses.replace(hd.overhead, lens="fisheye", fisheye_k=k, focal_px=f,
                              position_m=(2.0, 1.0, 3.0), look_at_m=(2.0, 2.0, 0.0))
    return dataclasses.replace(hd, preset="fisheye", overhead=cam)


HAND_LAID = LayingConfig(paper="roll:0.914", shift_sigma_m=0.002, turn_sigma_deg=0.03,
                         stretch=(0.001, 0.003))
"""A grid laid by hand (``simulate experiment --hand-laid``): printed on a 0.914 m roll, each
strip off by 2 mm (sigma, x and y), turned by 0.03 degrees (sigma) and stretched by 0.1-0.3 %
(issue 15's measurements of taped strips)."""
