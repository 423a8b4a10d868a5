"""Checks of a scene configuration: every value that can be checked before building the scene,
each error naming its key (``ball.diameter_m must be > 0, got -0.1``)."""

from __future__ import annotations

import math

from hitme.errors import InputError
from hitme.lens import LENS_MODELS
from hitme.limits import (
    CAMERA_HEIGHT,
    GRID_SIDE,
    TAG_SIDE,
    check_ball_diameter,
    check_metres,
    check_seed,
)
from simulate.config import (
    PRESETS,
    BallConfig,
    CameraConfig,
    GridConfig,
    LayingConfig,
    SceneConfig,
)
from simulate.errors import ConfigError


def _finite(name: str, value: float, *, positive: bool = False, nonnegative: bool = False) -> None:
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    if positive and value <= 0:
        raise ConfigError(f"{name} must be > 0, got {value!r}")
    if nonnegative and value < 0:
        raise ConfigError(f"{name} must be >= 0, got {value!r}")


def _interval(name: str, bounds: tuple[float, float], *, positive: bool = False) -> None:
    lo, hi = bounds
    _finite(f"{name}[0]", lo, positive=positive)
    _finite(f"{name}[1]", hi, positive=positive)
    if hi < lo:
        raise ConfigError(f"{name} must be an interval [low, high], got {list(bounds)}")


def _check_camera(name: str, cam: CameraConfig) -> None:
    if cam.width < 16 or cam.height < 16:
        raise ConfigError(f"{name}.width and height must be >= 16, got {cam.width}x{cam.height}")
    if cam.width % 2 or cam.height % 2:
        raise ConfigError(f"{name}.width and height must be even for H.264, "
                          f"got {cam.width}x{cam.height}")
    _finite(f"{name}.fps", cam.fps, positive=True)
    _finite(f"{name}.focal_px", cam.focal_px, positive=True)
    if cam.lens not in LENS_MODELS:
        raise ConfigError(f"{name}.lens must be one of {', '.join(LENS_MODELS)}, got {cam.lens!r}")
    for key in ("distortion", "fisheye_k"):
        for i, d in enumerate(getattr(cam, key)):
            _finite(f"{name}.{key}[{i}]", d)
    _finite(f"{name}.exposure_s", cam.exposure_s, nonnegative=True)
    if cam.exposure_s > 1.0 / cam.fps:
        raise ConfigError(f"{name}.exposure_s must not exceed the frame interval 1/fps")
    if cam.blur_samples < 1 or cam.supersample < 1 or cam.supersample > 8:
        raise ConfigError(f"{name}.blur_samples must be >= 1 and supersample in 1..8")
    for key in ("noise_sigma", "shot_noise", "lighting_gradient", "vignetting", "specular",
                "jitter_s"):
        _finite(f"{name}.{key}", getattr(cam, key), nonnegative=True)
    if cam.lighting_gradient >= 1 or cam.vignetting >= 1:
        raise ConfigError(f"{name}.lighting_gradient and vignetting must be < 1")
    if cam.jitter_s >= 0.25 / cam.fps:
        raise ConfigError(f"{name}.jitter_s must be below a quarter of the frame interval")
    if not 0 <= cam.drop_probability < 0.5:
        raise ConfigError(f"{name}.drop_probability must be in [0, 0.5)")
    _finite(f"{name}.clock_offset_s", cam.clock_offset_s)
    if not 0 <= cam.crf <= 51:
        raise ConfigError(f"{name}.crf must be in 0..51, got {cam.crf}")
    _check_sensor_timing(name, cam)


def _check_sensor_timing(name: str, cam: CameraConfig) -> None:
    _finite(f"{name}.readout_s", cam.readout_s, nonnegative=True)
    if cam.readout_s > 1.0 / cam.fps:
        raise ConfigError(f"{name}.readout_s must not exceed the frame interval 1/fps")
    _finite(f"{name}.flicker_hz", cam.flicker_hz, nonnegative=True)
    if not 0 <= cam.flicker_depth < 1:
        raise ConfigError(f"{name}.flicker_depth must be in [0, 1), got {cam.flicker_depth}")
    if cam.ae_steps < 0:
        raise ConfigError(f"{name}.ae_steps must be >= 0, got {cam.ae_steps}")
    if not (math.isfinite(cam.ae_step_stops) and 0 < cam.ae_step_stops <= 1):
        raise ConfigError(f"{name}.ae_step_stops must be in (0, 1], got {cam.ae_step_stops}")


def validate(cfg: SceneConfig) -> SceneConfig:
    """Check every value that can be checked without building the scene; return ``cfg``.

    Raises
    ------
    ConfigError
        Naming the offending key, e.g. ``ball.diameter_m must be > 0, got -0.1``.

    Examples
    --------
    >>> from simulate.presets import preset
    >>> validate(preset("small")).preset
    'small'
    """
    if cfg.preset not in PRESETS:
        raise ConfigError(f"unknown preset {cfg.preset!r}")
    _bounded(check_seed, cfg.seed, "seed")
    _finite("gravity_mps2", cfg.gravity_mps2, positive=True)
    _check_ball(cfg.ball)
    _check_throws(cfg)
    _check_grid(cfg.grid)
    _check_laying(cfg.laying)
    _check_cameras(cfg)
    _check_audio_and_light(cfg)
    return cfg


def _bounded(check, value, key: str, *args) -> None:
    """A :mod:`hitme.limits` check of one key, its error as this stage's ConfigError."""
    try:
        check(value, key, *args)
    except InputError as exc:
        raise ConfigError(str(exc)) from None


def _check_ball(b: BallConfig) -> None:
    _finite("ball.diameter_m", b.diameter_m, positive=True)
    _bounded(check_ball_diameter, b.diameter_m, "ball.diameter_m")
    _finite("ball.mass_kg", b.mass_kg, positive=True)
    _finite("ball.drag_coefficient", b.drag_coefficient, nonnegative=True)
    _finite("ball.air_density_kgpm3", b.air_density_kgpm3, nonnegative=True)
    if not 0 < b.restitution < 1:
        raise ConfigError(f"ball.restitution must be in (0, 1), got {b.restitution}")
    _finite("ball.friction", b.friction, nonnegative=True)
    if not 0 <= b.max_slip_fraction <= 1:
        raise ConfigError("ball.max_slip_fraction must be in [0, 1]")
    if not all(0 <= c <= 255 for c in b.colour_bgr):
        raise ConfigError("ball.colour_bgr values must be in 0..255")


def _check_throws(cfg: SceneConfig) -> None:
    b = cfg.ball
    t = cfg.throws
    if t.count < 1 and not cfg.explicit_throws:
        raise ConfigError(f"throws.count must be >= 1, got {t.count}")
    if t.bounces < 1:
        raise ConfigError(f"throws.bounces must be >= 1, got {t.bounces}")
    if not t.ranges_m:
        raise ConfigError("throws.ranges_m must hold at least one [low, high] band")
    for i, band in enumerate(t.ranges_m):
        _interval(f"throws.ranges_m[{i}]", band, positive=True)
    for key in ("bearing_deg", "miss_m", "horizontal_speed_mps"):
        _interval(f"throws.{key}", getattr(t, key))
    _interval("throws.release_height_m", t.release_height_m, positive=True)
    _interval("throws.time_to_first_bounce_s", t.time_to_first_bounce_s, positive=True)
    if t.release_height_m[0] <= b.diameter_m / 2:
        raise ConfigError("throws.release_height_m must be above the ball's radius")
    for key in ("hold_s", "lead_in_s", "gap_s", "tail_s", "grid_margin_m"):
        _finite(f"throws.{key}", getattr(t, key), nonnegative=True)
    _finite("throws.max_flight_s", t.max_flight_s, positive=True)
    for i, ex in enumerate(cfg.explicit_throws):
        for j, v in enumerate((*ex.release_m, *ex.velocity_mps)):
            _finite(f"throw[{i + 1}] value {j}", v)
        _finite(f"throw[{i + 1}].hold_s", ex.hold_s, nonnegative=True)
        if ex.release_m[2] <= b.diameter_m / 2:
            raise ConfigError(f"throw[{i + 1}].release_m must be above the ball's radius")


def _check_grid(g: GridConfig) -> None:
    _finite("grid.size_m", g.size_m, positive=True)
    _bounded(check_metres, g.size_m, "grid.size_m", GRID_SIDE)
    if g.cells < 1:
        raise ConfigError(f"grid.cells must be >= 1, got {g.cells}")
    _finite("grid.tag_size_m", g.tag_size_m, positive=True)
    _bounded(check_metres, g.tag_size_m, "grid.tag_size_m", TAG_SIDE)
    if g.tag_every < 1:
        raise ConfigError("grid.tag_every must be >= 1")
    _finite("grid.texture_px_per_m", g.texture_px_per_m, nonnegative=True)


def _check_laying(lay: LayingConfig) -> None:
    for key in ("shift_sigma_m", "turn_sigma_deg", "tag_sigma_m"):
        _finite(f"laying.{key}", getattr(lay, key), nonnegative=True)
    if lay.shift_sigma_m > 0.05 or lay.tag_sigma_m > 0.05:
        raise ConfigError("laying.shift_sigma_m and laying.tag_sigma_m are metres: at most "
                          "0.05 (a grid laid centimetres off is not a grid)")
    if lay.turn_sigma_deg > 5:
        raise ConfigError("laying.turn_sigma_deg must be at most 5 degrees")
    lo, hi = lay.stretch
    if not (math.isfinite(lo) and math.isfinite(hi) and -0.05 <= lo <= hi <= 0.05):
        raise ConfigError("laying.stretch must be [low, high] with -0.05 <= low <= high <= 0.05 "
                          "(a fraction: 0.002 is 0.2 %)")
    from grid.tiling import parse_paper

    try:
        parse_paper(lay.paper)
    except ValueError as exc:
        raise ConfigError(f"laying.paper: {exc}") from None


def _check_cameras(cfg: SceneConfig) -> None:
    b, g = cfg.ball, cfg.grid
    _check_camera("overhead", cfg.overhead)
    _check_camera("webcam", cfg.webcam)
    for i, v in enumerate((*cfg.overhead.position_m, *cfg.overhead.look_at_m)):
        _finite(f"overhead position/look_at value {i}", v)
    if cfg.overhead.position_m[2] <= b.diameter_m:
        raise ConfigError("overhead.position_m must be above the floor (z > ball diameter)")
    _bounded(check_metres, cfg.overhead.position_m[2], "overhead.position_m[2]", CAMERA_HEIGHT)
    w = cfg.webcam
    _finite("webcam.height_m", w.height_m, positive=True)
    _bounded(check_metres, w.height_m, "webcam.height_m", CAMERA_HEIGHT)
    for key in ("yaw_deg", "pitch_deg", "roll_deg"):
        _finite(f"webcam.{key}", getattr(w, key))
    _finite("webcam.room_half_m", w.room_half_m, positive=True)
    if w.room_half_m <= g.size_m:
        raise ConfigError("webcam.room_half_m must exceed grid.size_m (the room holds the grid)")
    if w.distractors < 0 or w.clutter < 0:
        raise ConfigError("webcam.distractors and webcam.clutter must be >= 0")


def _check_audio_and_light(cfg: SceneConfig) -> None:
    a = cfg.audio
    if a.sample_rate_hz not in (8000, 16000, 22050, 44100, 48000):
        raise ConfigError("audio.sample_rate_hz must be 8000, 16000, 22050, 44100 or 48000")
    _finite("audio.speed_of_sound_mps", a.speed_of_sound_mps, positive=True)
    _finite("audio.volume", a.volume, nonnegative=True)
    _finite("audio.noise", a.noise, nonnegative=True)
    ld = cfg.light_direction
    if not all(math.isfinite(v) for v in ld) or ld[2] <= 0:
        raise ConfigError("light_direction must point up (z > 0)")
