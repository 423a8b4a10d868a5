"""Scene configuration: frozen dataclasses and TOML overrides (presets: :mod:`simulate.presets`,
checks: :mod:`simulate.validation`).

A scene is fully described by a :class:`SceneConfig` (every value the simulator uses, the
seed included); ``scene.json`` stores it so a scene can be regenerated exactly. A TOML file
overrides any value of a preset, section by section::

    [ball]
    diameter_m = 0.067
    drag_coefficient = 0.47

    [laying]                  # the printed grid laid by hand (strips shifted, turned, stretched)
    shift_sigma_m = 0.002

    [overhead]
    fps = 60.0
    position_m = [2.0, 1.2, 4.5]

    [[throw]]                 # explicit throws replace the generated ones
    release_m = [3.0, 2.5, 1.1]
    velocity_mps = [-2.0, -1.5, -1.0]

Units are SI and carry their unit in the key name; angles are in degrees in the
configuration (``*_deg``) and in radians in files read by other tools (``*_rad``).
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hitme.ballistics import DEFAULT_BALL_DIAMETER_M, G_STANDARD
from simulate.errors import ConfigError

PRESETS: tuple[str, ...] = ("small", "paper", "hd", "phone", "actioncam", "fisheye")
RANGE_NAMES: tuple[str, ...] = ("near", "medium", "far")


@dataclass(frozen=True)
class BallConfig:
    """The ball and its contact with the floor.

    Attributes
    ----------
    diameter_m : float
        D; the paper's experiment ball is 0.17 m (docs/paper-errata.md, erratum 4).
    mass_kg : float
        Only used by air drag.
    colour_bgr : tuple of 3 int
        Albedo in OpenCV's BGR order (yellow by default).
    drag_coefficient : float
        Quadratic drag ``C_d``; 0 gives drag-free flight, computed exactly (analytic).
    air_density_kgpm3 : float
    restitution : float
        Vertical coefficient of restitution e: ``v_z' = -e v_z``.
    friction : float
        Coulomb friction coefficient mu of the floor contact.
    max_slip_fraction : float
        Largest fraction of the horizontal speed one bounce can remove (0.4: a non-spinning
        hollow ball that starts rolling, ``1 / (1 + m r^2 / I)`` with ``I = 2/3 m r^2``).
    """

    diameter_m: float = DEFAULT_BALL_DIAMETER_M
    mass_kg: float = 0.3
    colour_bgr: tuple[int, int, int] = (0, 215, 245)
    drag_coefficient: float = 0.0
    air_density_kgpm3: float = 1.2
    restitution: float = 0.75
    friction: float = 0.25
    max_slip_fraction: float = 0.4


@dataclass(frozen=True)
class ThrowsConfig:
    """How throws are generated (all random draws come from the scene's seed).

    Each throw is bounced toward the robot's vertex (the origin): its first bounce lands at a
    distance from the origin drawn from the throw's range band (``near``, ``medium``,
    ``far`` in turn), on a bearing drawn from ``bearing_deg``; the ball is released
    ``release_height_m`` up, moving toward the robot at a horizontal speed drawn from
    ``horizontal_speed_mps``, and reaches the first bounce after ``time_to_first_bounce_s``
    (aimed drag-free; with drag it lands a little short). The aim line misses the origin by a
    lateral offset drawn from ``miss_m``. Draws whose bounces would leave the grid (less
    ``grid_margin_m``) or whose ball would touch the robot's camera are redrawn.
    """

    count: int = 3
    ranges_m: tuple[tuple[float, float], ...] = ((1.0, 1.5), (1.5, 2.5), (2.5, 3.3))
    bearing_deg: tuple[float, float] = (25.0, 65.0)
    miss_m: tuple[float, float] = (-0.3, 0.3)
    horizontal_speed_mps: tuple[float, float] = (0.8, 3.0)
    release_height_m: tuple[float, float] = (0.9, 1.3)
    time_to_first_bounce_s: tuple[float, float] = (0.30, 0.42)
    bounces: int = 3
    hold_s: float = 0.0
    hand: bool = True
    """Draw the thrower's hand (a skin-coloured sphere gripping the ball) while it is held."""
    lead_in_s: float = 0.2
    gap_s: float = 0.3
    tail_s: float = 0.1
    max_flight_s: float = 5.0
    grid_margin_m: float = 0.15


@dataclass(frozen=True)
class ExplicitThrow:
    """A throw given by its release state instead of being generated."""

    release_m: tuple[float, float, float]
    velocity_mps: tuple[float, float, float]
    hold_s: float = 0.0


@dataclass(frozen=True)
class GridConfig:
    """The floor grid, laid out by :func:`hitme.gridlayout.layout_grid`."""

    size_m: float = 3.0
    cells: int = 30
    tag_size_m: float = 0.2
    tag_every: int = 5
    family: str = "tag36h11"
    texture_px_per_m: float = 0.0
    """Floor texture resolution; 0 chooses about twice the finest camera footprint."""


@dataclass(frozen=True)
class LayingConfig:
    """How the printed grid was laid on the floor (:mod:`simulate.laying`).

    The floor is printed as ``grid render`` tiles it on ``paper`` (strips of a roll, or
    sheets), and each strip or sheet is laid by hand: shifted by ``shift_sigma_m`` (each of x
    and y, Gaussian), turned about its centre by ``turn_sigma_deg`` (Gaussian) and stretched
    about its centre by a factor ``1 + s``, ``s`` uniform in ``stretch`` (paper in humid air:
    0.001-0.003). ``tag_sigma_m`` moves every tag on its own as well (tags placed one by one).
    All zero (the default): the grid lies exactly where grid.json says.
    """

    paper: str = "roll:0.914"
    shift_sigma_m: float = 0.0
    turn_sigma_deg: float = 0.0
    stretch: tuple[float, float] = (0.0, 0.0)
    tag_sigma_m: float = 0.0

    @property
    def perfect(self) -> bool:
        """True when nothing moves any tag."""
        return (self.shift_sigma_m == 0 and self.turn_sigma_deg == 0 and self.tag_sigma_m == 0
                and self.stretch == (0.0, 0.0))


@dataclass(frozen=True)
class CameraConfig:
    """Sensor, lens, timing and encoding shared by both cameras.

    ``focal_px`` is f in pixels (fx = fy); ``principal_offset_px`` moves the principal
    point from the image centre; ``lens`` is ``pinhole`` (``distortion``, OpenCV's ``k1, k2,
    p1, p2, k3``) or ``fisheye`` (``fisheye_k``, OpenCV's fisheye ``k1..k4``, :mod:`hitme.lens`).
    A frame's timestamp is the middle of its exposure; ``exposure_s`` > 0 gives motion blur
    integrated over ``blur_samples`` sub-frame renders. ``jitter_s`` (standard deviation of the
    frame-time jitter) and ``drop_probability`` make the frame rate variable; the exact times
    are always in ``frames_<camera>.csv`` and in the video's pts.
    The camera's clock reads ``t_true + clock_offset_s``.
    """

    width: int = 640
    height: int = 480
    fps: float = 30.0
    focal_px: float = 560.0
    principal_offset_px: tuple[float, float] = (0.0, 0.0)
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    lens: str = "pinhole"
    fisheye_k: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    exposure_s: float = 0.0
    blur_samples: int = 5
    supersample: int = 4
    noise_sigma: float = 0.0
    shot_noise: float = 0.0
    lighting_gradient: float = 0.0
    vignetting: float = 0.0
    shading: bool = True
    specular: float = 0.35
    shadow: bool = True
    jitter_s: float = 0.0
    drop_probability: float = 0.0
    clock_offset_s: float = 0.0
    crf: int = 20
    encoder_preset: str = "veryfast"
    readout_s: float = 0.0
    """Rolling shutter: row v is exposed ``readout_s * v / H`` after row 0 (0: global)."""
    flicker_hz: float = 0.0
    """The light's modulation frequency (100 or 120: twice the mains); 0: steady light."""
    flicker_depth: float = 0.0
    """Modulation ``(L_max - L_min) / (L_max + L_min)`` of the light (IEEE 1789)."""
    ae_steps: int = 0
    """Auto-exposure adjustments at random frames: the gain and the exposure in turn."""
    ae_step_stops: float = 1.0 / 3.0
    """Size of each adjustment, stops (x 2^(+-stops), kept within one stop of the start)."""


@dataclass(frozen=True)
class OverheadConfig(CameraConfig):
    """The overhead camera: its centre, the floor point it looks at, and a roll."""

    width: int = 640
    height: int = 480
    focal_px: float = 600.0
    position_m: tuple[float, float, float] = (1.5, 1.1, 4.2)
    look_at_m: tuple[float, float, float] = (1.5, 1.5, 0.0)
    roll_deg: float = 0.0


@dataclass(frozen=True)
class WebcamConfig(CameraConfig):
    """The robot's camera on the origin vertex (frame P, :class:`hitme.camera.RobotPose`).

    ``yaw_deg`` is the heading of the optical axis counter-clockwise from x_G (45: along the
    grid's diagonal), ``pitch_deg`` tilts it up, ``roll_deg`` turns the image clockwise.
    """

    focal_px: float = 560.0
    position_m: tuple[float, float] = (0.0, 0.0)
    height_m: float = 0.1
    yaw_deg: float = 45.0
    pitch_deg: float = 8.0
    roll_deg: float = 0.0
    room_half_m: float = 6.0
    distractors: int = 3
    clutter: int = 8


@dataclass(frozen=True)
class AudioConfig:
    """Impact sound: a damped transient per bounce, delayed by sound travel to each camera."""

    enabled: bool = False
    sample_rate_hz: int = 48000
    speed_of_sound_mps: float = 343.0
    volume: float = 0.5
    noise: float = 0.002


@dataclass(frozen=True)
class SceneConfig:
    """Everything the simulator uses; ``scene.json`` stores it with the seed."""

    seed: int = 1
    preset: str = "small"
    gravity_mps2: float = G_STANDARD
    ball: BallConfig = field(default_factory=BallConfig)
    throws: ThrowsConfig = field(default_factory=ThrowsConfig)
    explicit_throws: tuple[ExplicitThrow, ...] = ()
    grid: GridConfig = field(default_factory=GridConfig)
    laying: LayingConfig = field(default_factory=LayingConfig)
    overhead: OverheadConfig = field(default_factory=OverheadConfig)
    webcam: WebcamConfig = field(default_factory=WebcamConfig)
    audio: AudioConfig = field(default_factory=AudioConfig)
    light_direction: tuple[float, float, float] = (0.3, -0.4, 1.0)
    """Direction toward the (distant) light in G: the ball's shading, and its shadow on the floor
    along it (:mod:`simulate.render`, Shadow)."""


# --- TOML overrides ------------------------------------------------------------------------

_SECTIONS = {"ball", "throws", "grid", "laying", "overhead", "webcam", "audio"}


def _coerce(value: Any, annotation: Any, key: str, source: str) -> Any:
    """Convert a TOML value to the field's annotated type, or raise naming the key."""
    origin = typing.get_origin(annotation)
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {value!r}", source)
        return value
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be a whole number, got {value!r}", source)
        return value
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key} must be a number, got {value!r}", source)
        return float(value)
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {value!r}", source)
        return value
    if origin is tuple:
        args = typing.get_args(annotation)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key} must be a list, got {value!r}", source)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], key, source) for v in value)
        if len(value) != len(args):
            raise ConfigError(f"{key} must have {len(args)} values, got {len(value)}", source)
        return tuple(_coerce(v, a, key, source) for v, a in zip(value, args, strict=True))
    if origin in (typing.Union, types.UnionType):
        raise ConfigError(f"{key} cannot be set from a file", source)
    raise ConfigError(f"{key} has an unsupported type", source)


def _replace(obj: Any, values: dict[str, Any], section: str, source: str) -> Any:
    hints = typing.get_type_hints(type(obj))
    names = {f.name for f in dataclasses.fields(obj)}
    changes = {}
    for key, value in values.items():
        if key not in names:
            raise ConfigError(f"unknown key {section}.{key} (known: {', '.join(sorted(names))})",
                              source)
        changes[key] = _coerce(value, hints[key], f"{section}.{key}", source)
    return dataclasses.replace(obj, **changes)


def apply_overrides(base: SceneConfig, table: dict[str, Any], source: str = "config") -> SceneConfig:
    """Return ``base`` with the values of a parsed TOML table applied.

    Examples
    --------
    >>> from simulate.presets import preset
    >>> cfg = apply_overrides(preset("small"), {"ball": {"diameter_m": 0.067}})
    >>> cfg.ball.diameter_m, cfg.overhead.width
    (0.067, 640)
    """
    cfg = base
    top: dict[str, Any] = {}
    for key, value in table.items():
        if key in _SECTIONS:
            if not isinstance(value, dict):
                raise ConfigError(f"[{key}] must be a table", source)
            cfg = dataclasses.replace(cfg, **{key: _replace(getattr(cfg, key), value, key, source)})
        elif key == "throw":
            if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
                raise ConfigError("throw must be an array of tables ([[throw]])", source)
            throws = []
            for i, entry in enumerate(value):
                missing = {"release_m", "velocity_mps"} - set(entry)
                if missing:
                    raise ConfigError(f"throw {i + 1} is missing {', '.join(sorted(missing))}",
                                      source)
                hold = entry.get("hold_s", 0.0)
                throws.append(_replace(ExplicitThrow((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), hold),
                                       entry, f"throw[{i + 1}]", source))
            cfg = dataclasses.replace(cfg, explicit_throws=tuple(throws))
        else:
            top[key] = value
    if top:
        cfg = _replace(cfg, top, "scene", source)
    return cfg


def load_config(path: str | os.PathLike, base: SceneConfig) -> SceneConfig:
    """Read a TOML scene file and apply it over ``base`` (a preset)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError("no such configuration file", str(p))
    try:
        table = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"not a valid TOML file ({exc})", str(p)) from None
    named = table.pop("preset", base.preset)
    if named != base.preset:
        raise ConfigError(f"the file is for preset {named!r} but the preset is {base.preset!r} "
                          f"(choose it with --preset)", str(p))
    cfg = apply_overrides(base, table, str(p))
    try:
        from simulate.validation import validate

        return validate(cfg)
    except ConfigError as exc:
        # A value out of range came from this file: say which file.
        if exc.source is None:
            raise ConfigError(exc.message, str(p)) from None
        raise


def to_dict(cfg: SceneConfig) -> dict[str, Any]:
    """The configuration as plain JSON-ready values (for ``scene.json``)."""
    return dataclasses.asdict(cfg)


def from_dict(table: dict[str, Any]) -> SceneConfig:
    """Rebuild a configuration from :func:`to_dict`'s output (``scene.json["config"]``).

    Examples
    --------
    >>> from simulate.presets import preset
    >>> cfg = preset("hd")
    >>> from_dict(to_dict(cfg)) == cfg
    True
    """
    t = dict(table)
    from simulate.presets import preset

    base = preset(t.pop("preset", "small"))
    explicit = t.pop("explicit_throws", [])
    if explicit:
        t["throw"] = explicit
    # Presets are starting points only: every stored value is applied over one.
    for section in _SECTIONS:
        if section in t:
            t[section] = dict(t[section])
    cfg = apply_overrides(base, t, "scene.json")
    return dataclasses.replace(cfg, preset=base.preset)
