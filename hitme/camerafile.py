r"""Camera files: every variant the tools read, detected from the content, and the one writer.

A camera file is YAML read through OpenCV's FileStorage (docs/formats.md, "Camera file"). The
format is recognised from the keys, never the suffix:

``opencv``
    hitme's own files and those of OpenCV's calibration samples (``camera_matrix`` and
    ``distortion_coefficients`` as ``!!opencv-matrix``, ``image_width``, ``image_height``;
    other keys such as ``calibration_time``, ``flags`` or ``avg_reprojection_error`` are
    ignored), optionally with the pose ``rvec``/``tvec`` and ``rolling_shutter_readout_s``.
``ros``
    a ROS ``camera_info`` YAML: the same key names, matrices as plain ``{rows, cols, data}``
    maps, the lens in ``distortion_model`` (``plumb_bob``, ``rational_polynomial``,
    ``equidistant``); ``rectification_matrix`` and ``projection_matrix`` concern stereo
    rectification and are not used.
``kalibr``
    a Kalibr camchain (read only): ``cam0: {camera_model, intrinsics: [fu, fv, pu, pv],
    distortion_model, distortion_coeffs, resolution: [w, h]}``.

Every matrix is read from the numbers as written (never through OpenCV's typed ``mat()``,
which turns text into an exception and clamps 600 to 255 under ``dt: u``): text, a non-float
``dt`` or a wrong count is refused in one line naming the file and the key.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from hitme.camera import READOUT_KEY, CameraModel, check_readout_s
from hitme.errors import InputError
from hitme.lens import FISHEYE, PINHOLE

MODEL_KEY = "distortion_model"
"""The lens model's key (hitme's and ROS's name): ``pinhole`` or ``fisheye`` when written."""

# The names other tools give the two models, and the coefficient counts each name allows.
_MODEL_NAMES: dict[str, tuple[str, tuple[int, ...]]] = {
    "pinhole": (PINHOLE, (4, 5, 8, 12, 14)),
    "plumb_bob": (PINHOLE, (5,)),
    "rational_polynomial": (PINHOLE, (8,)),
    "radtan": (PINHOLE, (4,)),
    "fisheye": (FISHEYE, (4,)),
    "equidistant": (FISHEYE, (4,)),
}

MAX_CAMERA_DISTANCE_M = 100.0
"""A pose whose camera centre lies farther than this from the grid's origin is refused: no
lab's camera hangs 100 m from its floor grid, while a pose written in millimetres puts a
camera 3 m away at 3000 "metres"."""

# OpenCV's FileStorage element types (the dt letter) that hold floating-point numbers.
_FLOAT_DT = {"d": "64-bit float", "f": "32-bit float"}
_OTHER_DT = {"u": "8-bit unsigned", "c": "8-bit signed", "w": "16-bit unsigned",
             "s": "16-bit signed", "i": "32-bit integer", "h": "16-bit float"}


@dataclass(frozen=True)
class CameraFile:
    """What a camera file states, checked, in any lens model.

    Attributes
    ----------
    camera_matrix : ndarray, shape (3, 3)
        K, pixels.
    distortion : ndarray
        The model's coefficients: pinhole k1, k2, p1, p2[, k3...] or fisheye k1..k4.
    model : str
        ``"pinhole"`` or ``"fisheye"``.
    width, height : int or None
        The image size the calibration is for; None when the file does not state it.
    rvec, tvec : ndarray, shape (3,), or None
        Pose G -> CV, metres.
    readout_s : float or None
        ``rolling_shutter_readout_s``; None when not stated.
    format : str
        ``"opencv"``, ``"ros"`` or ``"kalibr"``.
    source : str
        The file.
    """

    camera_matrix: NDArray[np.float64]
    distortion: NDArray[np.float64]
    model: str
    width: int | None
    height: int | None
    rvec: NDArray[np.float64] | None
    tvec: NDArray[np.float64] | None
    readout_s: float | None
    format: str
    source: str


def _fail(message: str, source: str) -> InputError:
    return InputError(message, source)


def _numbers(node, key: str, src: str, count: int | None = None) -> NDArray[np.float64]:
    """The numbers of a YAML sequence, as written (text is refused, naming the key)."""
    if not node.isSeq():
        raise _fail(f"key {key} must be a list of numbers", src)
    values = []
    for i in range(node.size()):
        item = node.at(i)
        if not (item.isReal() or item.isInt()):
            text = item.string() if item.isString() else "not a number"
            raise _fail(f"key {key}: element {i} is {text!r}, not a number", src)
        values.append(item.real())
    if count is not None and len(values) != count:
        raise _fail(f"key {key} must hold {count} numbers, got {len(values)}", src)
    out = np.array(values, dtype=np.float64)
    if not np.isfinite(out).all():
        raise _fail(f"key {key} must be finite numbers (no NaN or inf)", src)
    return out


def _matrix(fs, key: str, src: str, required: bool = True) -> NDArray[np.float64] | None:
    """A matrix ``{rows, cols[, dt], data}`` (OpenCV's ``!!opencv-matrix`` or ROS's map)."""
    node = fs.getNode(key)
    if node.empty():
        if required:
            raise _fail(f"missing key {key}", src)
        return None
    if not node.isMap() or node.getNode("data").empty():
        raise _fail(f"key {key} is not a matrix (rows, cols, data)", src)
    dt_node = node.getNode("dt")
    dt = dt_node.string() if dt_node.isString() else ("d" if dt_node.empty() else "?")
    if dt not in _FLOAT_DT:
        kind = _OTHER_DT.get(dt, "not a float type")
        raise _fail(f"key {key} is stored as dt: {dt} ({kind}), which does not hold its values "
                    "exactly: store it as dt: d", src)
    sizes = node.getNode("sizes")  # !!opencv-nd-matrix: what FileStorage makes of a 1-D array
    if sizes.isSeq() and node.getNode("rows").empty():
        shape = tuple(int(v) for v in _numbers(sizes, f"{key}.sizes", src))
        if len(shape) not in (1, 2) or min(shape, default=0) < 1:
            raise _fail(f"key {key} must be a vector or a 2-D matrix", src)
    else:
        shape = tuple(_whole(node.getNode(k), f"{key}.{k}", src) for k in ("rows", "cols"))
    data = _numbers(node.getNode("data"), f"{key}.data", src, int(np.prod(shape)))
    if dt == "f" and (np.abs(data) > np.finfo(np.float32).max).any():
        raise _fail(f"key {key} holds values too large for its dt: f", src)
    return data.reshape(shape)


def _whole(node, key: str, src: str) -> int:
    """A whole number > 0 (an image size, a matrix's rows)."""
    if node.isInt() or (node.isReal() and float(node.real()).is_integer()):
        value = int(node.real())
        if value > 0:
            return value
    raise _fail(f"key {key} must be a whole number > 0", src)


def _size(fs, src: str, width_key: str = "image_width",
          height_key: str = "image_height") -> tuple[int | None, int | None]:
    w, h = fs.getNode(width_key), fs.getNode(height_key)
    if w.empty() and h.empty():
        return None, None
    if w.empty() or h.empty():
        raise _fail(f"missing key {width_key if w.empty() else height_key}", src)
    return _whole(w, width_key, src), _whole(h, height_key, src)


def _readout(fs, src: str) -> float | None:
    node = fs.getNode(READOUT_KEY)
    if node.empty():
        return None
    if not (node.isReal() or node.isInt()):
        raise _fail(f"{READOUT_KEY} must be a number of seconds", src)
    try:
        return check_readout_s(node.real())
    except ValueError as exc:
        raise _fail(str(exc), src) from None


def _model(fs, n_coeffs: int, src: str) -> str:
    """The lens model a file states: ``distortion_model`` (hitme, ROS) or OpenCV's
    tutorial's ``fisheye_model: 0|1``; pinhole when neither is there."""
    node, legacy = fs.getNode(MODEL_KEY), fs.getNode("fisheye_model")
    model, counts = _MODEL_NAMES["pinhole"]
    if not node.empty():
        name = node.string() if node.isString() else ""
        if name not in _MODEL_NAMES:
            raise _fail(f"unknown {MODEL_KEY} {name or 'value'!r} (known: "
                        f"{', '.join(_MODEL_NAMES)})", src)
        model, counts = _MODEL_NAMES[name]
    if not legacy.empty():
        if not legacy.isInt() or int(legacy.real()) not in (0, 1):
            raise _fail("key fisheye_model must be 0 or 1", src)
        said = FISHEYE if int(legacy.real()) else PINHOLE
        if not node.empty() and said != model:
            raise _fail(f"fisheye_model: {int(legacy.real())} contradicts {MODEL_KEY}", src)
        model, counts = _MODEL_NAMES[said]
    if n_coeffs not in counts:
        raise _fail(f"the {model} lens model takes {' or '.join(map(str, counts))} "
                    f"distortion coefficients, got {n_coeffs}", src)
    return model


def _pose(fs, src: str) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None]:
    rvec, tvec = _matrix(fs, "rvec", src, False), _matrix(fs, "tvec", src, False)
    if (rvec is None) != (tvec is None):
        raise _fail(f"missing key {'tvec' if tvec is None else 'rvec'} (a pose needs both)", src)
    if rvec is None:
        return None, None
    for key, v in (("rvec", rvec), ("tvec", tvec)):
        if v.size != 3:
            raise _fail(f"key {key} must hold 3 numbers, got {v.size}", src)
    rvec, tvec = rvec.ravel(), tvec.ravel()
    centre = -cv2.Rodrigues(rvec)[0].T @ tvec
    distance = float(np.linalg.norm(centre))
    if distance > MAX_CAMERA_DISTANCE_M:
        raise _fail(f"the pose puts the camera {distance:.4g} m from the grid's origin (more "
                    f"than {MAX_CAMERA_DISTANCE_M:g} m): is tvec in millimetres? It must be "
                    "in metres", src)
    return rvec, tvec


def _check_matrix(kmat: NDArray[np.float64], src: str) -> None:
    if kmat.shape != (3, 3):
        raise _fail(f"key camera_matrix must be 3 x 3, got shape {kmat.shape}", src)
    if not np.allclose(kmat[2], [0.0, 0.0, 1.0]) or kmat[1, 0] != 0.0:
        raise _fail("key camera_matrix must be fx, s, cx; 0, fy, cy; 0, 0, 1", src)
    if not (kmat[0, 0] > 0 and kmat[1, 1] > 0):
        raise _fail(f"focal lengths must be > 0, got fx={kmat[0, 0]:g}, fy={kmat[1, 1]:g}", src)


def _coefficients(d: NDArray[np.float64], key: str, src: str) -> NDArray[np.float64]:
    if d.ndim == 2 and min(d.shape) != 1:
        raise _fail(f"key {key} must be one row or one column", src)
    return d.ravel()


def _read_opencv(fs, src: str) -> CameraFile:
    """hitme's files, OpenCV's calibration samples' and ROS ``camera_info`` (same key names)."""
    kmat = _matrix(fs, "camera_matrix", src)
    _check_matrix(kmat, src)
    dist = _coefficients(_matrix(fs, "distortion_coefficients", src),
                         "distortion_coefficients", src)
    model = _model(fs, dist.size, src)
    width, height = _size(fs, src)
    rvec, tvec = _pose(fs, src)
    ros = fs.getNode("camera_matrix").getNode("dt").empty()
    return CameraFile(kmat, dist, model, width, height, rvec, tvec, _readout(fs, src),
                      "ros" if ros else "opencv", src)


_KALIBR_MODELS = ("radtan", "equidistant", "none")
"""Kalibr's distortion models: ``radtan`` is OpenCV's pinhole k1, k2, p1, p2, ``equidistant``
OpenCV's fisheye k1..k4; ``none`` states no distortion."""


def _read_kalibr(fs, cams: list[str], src: str) -> CameraFile:
    """A Kalibr camchain holding one camera (which of several is meant is not guessed)."""
    if len(cams) != 1:
        raise _fail(f"a Kalibr camchain of {len(cams)} cameras ({', '.join(cams)}): which one "
                    "is meant is ambiguous; keep only that camera's block, as cam0", src)
    cam = fs.getNode(cams[0])
    kind = cam.getNode("camera_model")
    if not (kind.isString() and kind.string() == "pinhole"):
        name = kind.string() if kind.isString() else "missing"
        raise _fail(f"{cams[0]}.camera_model {name!r}: only Kalibr's pinhole camera is read", src)
    fu, fv, pu, pv = _numbers(cam.getNode("intrinsics"), f"{cams[0]}.intrinsics", src, 4)
    kmat = np.array([[fu, 0.0, pu], [0.0, fv, pv], [0.0, 0.0, 1.0]])
    _check_matrix(kmat, src)
    dm = cam.getNode("distortion_model")
    name = dm.string() if dm.isString() else "missing"
    if name not in _KALIBR_MODELS:
        raise _fail(f"{cams[0]}.distortion_model {name!r}: known are "
                    f"{', '.join(_KALIBR_MODELS)}", src)
    if name == "none":
        dist, model = np.zeros(5), PINHOLE
    else:
        dist = _numbers(cam.getNode("distortion_coeffs"), f"{cams[0]}.distortion_coeffs", src, 4)
        model = _MODEL_NAMES[name][0]
    res = cam.getNode("resolution")
    if res.empty():
        raise _fail(f"missing key {cams[0]}.resolution", src)
    w, h = _numbers(res, f"{cams[0]}.resolution", src, 2)
    if not (w.is_integer() and h.is_integer() and w > 0 and h > 0):
        raise _fail(f"key {cams[0]}.resolution must be two whole numbers > 0", src)
    return CameraFile(kmat, dist, model, int(w), int(h), None, None, None, "kalibr", src)


def read_camera_file(path: str | os.PathLike) -> CameraFile:
    """Read and check a camera file of any variant and lens model (module docstring).

    Raises
    ------
    InputError
        Missing or unreadable file, an unknown layout, or a bad key, naming the file (and
        the key) in one line.
    """
    p = Path(path)
    src = str(p)
    if not p.is_file():
        raise _fail("no such camera file", src)
    try:
        fs = cv2.FileStorage(src, cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError):
        # OpenCV reports a parse failure as cv2.error, or as SystemError from the binding.
        raise _fail("not a YAML file OpenCV's FileStorage can read", src) from None
    try:
        if not fs.isOpened() or not fs.root().isMap():
            raise _fail("not a YAML file OpenCV's FileStorage can read", src)
        keys = list(fs.root().keys())
        cams = [k for k in keys if re.fullmatch(r"cam\d+", k) and fs.getNode(k).isMap()]
        if "camera_matrix" in keys:
            return _read_opencv(fs, src)
        if cams:
            return _read_kalibr(fs, cams, src)
        raise _fail("missing key camera_matrix (not an OpenCV, ROS camera_info or Kalibr "
                    "camera file)", src)
    finally:
        fs.release()


def _frame_size(video: str | os.PathLike) -> tuple[int, int]:
    from hitme.video import open_video

    container = open_video(video)
    try:
        ctx = container.streams.video[0].codec_context
        return int(ctx.width), int(ctx.height)
    finally:
        container.close()


def load_camera(path: str | os.PathLike, video: str | os.PathLike | None = None,
                on_warning: Callable[[str], None] | None = None) -> CameraModel:
    """A camera file as the tools use it: a :class:`~hitme.camera.CameraModel` of its lens
    model (pinhole or fisheye).

    Parameters
    ----------
    path : path-like
        The camera file, of any variant :func:`read_camera_file` reads.
    video : path-like, optional
        The footage the camera filmed: when the file states no image size, the video's
        frame size is taken, with a warning (the video is opened only then).
    on_warning : callable, optional
        Called with each warning line (the file is named in it).

    Raises
    ------
    InputError
        Everything :func:`read_camera_file` refuses; no image size in the file and no
        footage to take it from.
    """
    cam = read_camera_file(path)
    src = cam.source
    width, height = cam.width, cam.height
    if width is None:
        if video is None:
            raise _fail("states no image size (image_width, image_height) and there is no "
                        "video to take it from", src)
        width, height = _frame_size(video)
        cx, cy = cam.camera_matrix[0, 2], cam.camera_matrix[1, 2]
        if not (0 <= cx <= width and 0 <= cy <= height):
            raise _fail(f"states no image size, and its principal point ({cx:g}, {cy:g}) lies "
                        f"outside the video's {width}x{height} image", src)
        if on_warning is not None:
            on_warning(f"{src}: states no image size (image_width, image_height); using the "
                       f"video's {width}x{height}")
    try:
        return CameraModel(cam.camera_matrix, cam.distortion, width, height, cam.rvec,
                           cam.tvec, source=src, rolling_shutter_readout_s=cam.readout_s,
                           model=cam.model)
    except ValueError as exc:
        raise _fail(str(exc), src) from None


def save_camera(path: str | os.PathLike, camera: CameraModel,
                notes: dict[str, object] | None = None) -> None:
    """Write a camera file atomically (hitme's OpenCV FileStorage YAML, ``opencv`` format).

    ``notes`` are extra keys written after the camera (a calibration's figures,
    :func:`hitme.calibration.calibration_notes`); the readers ignore them. The YAML is made in
    memory and written by Python, so a full disk is an error rather than a file OpenCV
    truncated without saying so.
    """
    from hitme.fileio import write_text_atomic

    fs = cv2.FileStorage("camera.yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write("camera_matrix", camera.camera_matrix)
    fs.write("distortion_coefficients", camera.distortion.reshape(1, -1))
    fs.write(MODEL_KEY, camera.model)
    fs.write("image_width", int(camera.width))
    fs.write("image_height", int(camera.height))
    if camera.has_pose:
        fs.write("rvec", camera.rvec.reshape(3, 1))
        fs.write("tvec", camera.tvec.reshape(3, 1))
    if camera.rolling_shutter_readout_s is not None:
        fs.write(READOUT_KEY, float(camera.rolling_shutter_readout_s))
    for key, value in (notes or {}).items():
        fs.write(key, value)
    write_text_atomic(path, fs.releaseAndGetString())
