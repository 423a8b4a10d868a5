"""The tag module: orientation, corner order, pixel convention, filters, one detector."""

from __future__ import annotations

import ctypes
import re

import cv2
import numpy as np
import pytest

from hitme import tags
from hitme.gridfile import FAMILIES, get_family
from hitme.tag_refinement import refine_corners

PX = 12  # pixels per bit of the rendered test tags
QUIET = 3  # white bits around them


def _canvas(family: str, tag_id: int, offset=(37, 41), size=(260, 300), blur=0.0):
    """A tag pasted at an integer offset: its black border's outer corners are known exactly."""
    img = tags.tag_image(family, tag_id, border_px_per_bit=PX)
    canvas = np.full(size, 255, np.uint8)
    ox, oy = offset
    canvas[oy : oy + img.shape[0], ox : ox + img.shape[1]] = img
    if blur:
        canvas = cv2.GaussianBlur(canvas, (0, 0), blur)
    side = img.shape[0]
    lo_x, lo_y, hi_x, hi_y = ox - 0.5, oy - 0.5, ox + side - 0.5, oy + side - 0.5
    truth = np.array([[lo_x, lo_y], [hi_x, lo_y], [hi_x, hi_y], [lo_x, hi_y]])  # TL TR BR BL
    return canvas, truth


def _rot90_points(points, shape, k):
    """Where OpenCV-convention points go under ``np.rot90(img, k)`` (counter-clockwise)."""
    p = np.asarray(points, float)
    h, w = shape
    for _ in range(k % 4):
        p = np.stack([p[..., 1], (w - 1) - p[..., 0]], axis=-1)
        h, w = w, h
    return p


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_tag_image_geometry_and_cached_orientation(family):
    bits = tags.tag_bits(family, 1)
    b = get_family(family).border_bits
    assert bits.shape == (b, b)
    assert bits[0].all() and bits[-1].all() and bits[:, 0].all() and bits[:, -1].all()
    img = tags.tag_image(family, 1, border_px_per_bit=4, quiet_bits=2)
    assert img.shape == ((b + 4) * 4,) * 2 and img.dtype == np.uint8
    assert (img[:8] == 255).all() and (img[8:12, 8:-8] == 0).all()
    np.testing.assert_array_equal(img[8:-8:4, 8:-8:4] == 0, bits)
    # measured once, then read from the module's cache
    assert tags._QUARTER_TURNS[family] == tags.official_quarter_turns(family)


class _ImageU8(ctypes.Structure):
    _fields_ = [("width", ctypes.c_int32), ("height", ctypes.c_int32),
                ("stride", ctypes.c_int32), ("buf", ctypes.POINTER(ctypes.c_uint8))]


def _c_library_drawing(family: str, tag_id: int) -> np.ndarray:
    """The AprilTag C library's own drawing of a tag (``apriltag_to_image``), via the module's
    one detector (no second instance)."""
    tags.detect_tags(np.full((8, 8), 255, np.uint8), family=family)  # that family's detector
    detector = tags._DETECTOR
    lib = ctypes.CDLL(detector.libc._name)  # own prototypes: pupil's are left as they are
    lib.apriltag_to_image.restype = ctypes.POINTER(_ImageU8)
    lib.apriltag_to_image.argtypes = [ctypes.c_void_p, ctypes.c_uint32]
    lib.image_u8_destroy.argtypes = [ctypes.POINTER(_ImageU8)]
    lib.image_u8_destroy.restype = None
    ptr = lib.apriltag_to_image(ctypes.cast(detector.tag_families[family], ctypes.c_void_p),
                                tag_id)
    im = ptr.contents
    pixels = np.ctypeslib.as_array(im.buf, shape=(im.height, im.stride))[:, : im.width].copy()
    lib.image_u8_destroy(ptr)
    return pixels


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_tag_image_matches_the_c_library_drawing(family):
    """An independent oracle for the orientation: the data bits of ``tag_image`` are those
    the AprilTag C library itself draws (its border drawing differs between versions, so only
    the data area, inside the black border, is compared)."""
    b = get_family(family).border_bits
    for tag_id in (0, 1, 7, get_family(family).codes - 1):
        ours = tags.tag_image(family, tag_id, border_px_per_bit=1, quiet_bits=1)
        theirs = _c_library_drawing(family, tag_id)
        assert theirs.shape == ours.shape == (b + 2, b + 2)
        np.testing.assert_array_equal(ours[2:b, 2:b] > 127, theirs[2:b, 2:b] > 127)
        # and no other quarter turn (or mirror) would match
        for k in (1, 2, 3):
            assert not np.array_equal(np.rot90(ours, k)[2:b, 2:b] > 127, theirs[2:b, 2:b] > 127)
        assert not np.array_equal(ours[2:b, 2:b][:, ::-1] > 127, theirs[2:b, 2:b] > 127)


def test_tag_image_rejects_unknown_ids_and_families():
    with pytest.raises(ValueError, match="outside tag16h5's ids"):
        tags.tag_image("tag16h5", 30)
    with pytest.raises(ValueError, match="unknown tag family"):
        tags.tag_image("tag36h10", 0)


@pytest.mark.parametrize("blur", [0.0, 1.2])
def test_apriltag_half_pixel_offset_is_corrected(blur):
    """Regression pin (docs/grid-render.md, apriltag issue #121): the C library's +0.5 px is removed."""
    canvas, truth = _canvas("tag36h11", 5, blur=blur)
    # edges on pixel edges: the C library's unrefined corners are exact once shifted
    found = tags.detect_tags(canvas, refine_edges=False, corner_refine="none")
    assert found.ids.tolist() == [5]
    np.testing.assert_allclose(found.corners_px[0], truth, atol=0.05)
    refined = tags.detect_tags(canvas)
    np.testing.assert_allclose(refined.corners_px[0], truth, atol=0.05)
    # without the correction the corners would be half a pixel off in both axes
    raw = tags._detect_apriltag_raw(canvas, "tag36h11", 1.0, 0.0, False, 0.25)
    np.testing.assert_allclose(raw[0][1][::-1] - truth, 0.5, atol=0.05)


@pytest.mark.parametrize("backend", tags.BACKENDS)
@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_corner_order_follows_the_physical_tag_under_rotation(backend, k):
    """TL stays the official image's top-left corner wherever the tag is turned."""
    canvas, truth = _canvas("tag36h11", 11, blur=1.0)
    turned = np.ascontiguousarray(np.rot90(canvas, k))
    expected = _rot90_points(truth, canvas.shape, k)
    raw = tags.detect_tags(turned, backend=backend, refine_edges=False, corner_refine="none")
    assert raw.ids.tolist() == [11]
    np.testing.assert_allclose(raw.corners_px[0], expected, atol=0.2)
    found = tags.detect_tags(turned, backend=backend)
    np.testing.assert_allclose(found.corners_px[0], expected, atol=0.05)


@pytest.mark.parametrize("family", ["tag25h9", "tag16h5"])
def test_other_families_both_backends(family):
    canvas, truth = _canvas(family, 2, blur=1.0)
    for backend in tags.BACKENDS:
        found = tags.detect_tags(canvas, family=family, backend=backend)
        assert found.ids.tolist() == [2]
        np.testing.assert_allclose(found.corners_px[0], truth, atol=0.2)


def test_filters_expected_ids_border_and_margin():
    canvas, _ = _canvas("tag36h11", 5, blur=1.0)
    assert len(tags.detect_tags(canvas, expected_ids=[5, 6])) == 1
    assert len(tags.detect_tags(canvas, expected_ids=[6])) == 0
    # the black border starts 20 px from the image's left edge (corner x = 19.5)
    near, truth = _canvas("tag36h11", 5, offset=(20, 41), blur=0.0)
    assert truth[0, 0] == 19.5
    assert len(tags.detect_tags(near, min_border_px=19.9)) == 1
    assert len(tags.detect_tags(near, min_border_px=20.1)) == 0
    # its quiet zone must be in the image: 12 px (one bit) from the edge is the limit
    assert len(tags.detect_tags(_canvas("tag36h11", 5, offset=(13, 41))[0])) == 1
    assert len(tags.detect_tags(_canvas("tag36h11", 5, offset=(11, 41))[0])) == 0
    # 1 px from the edge the C library puts the corner ~5 px inwards: the default drops it
    edge, truth = _canvas("tag36h11", 5, offset=(1, 41), blur=0.0)
    assert len(tags.detect_tags(edge)) == 0
    raw = tags._detect_apriltag_raw(edge, "tag36h11", 1.0, 0.0, False, 0.25)
    assert np.abs(tags.apriltag_to_design(raw[0][1]) - truth).max() > 1.0
    # a faint tag has a small decision margin
    faint = (200 + canvas.astype(np.int32) * 55 // 255).astype(np.uint8)
    margin = tags.detect_tags(faint, min_decision_margin=0).decision_margin
    assert len(margin) == 1
    assert len(tags.detect_tags(faint, min_decision_margin=float(margin[0]) + 1)) == 0
    aruco = tags.detect_tags(canvas, backend="aruco")
    assert np.isnan(aruco.decision_margin).all() and (aruco.hamming == 0).all()


def test_hamming_filter_drops_corrected_codes():
    bits = tags.tag_bits("tag36h11", 9)
    flipped = bits.copy()
    flipped[3, 3] = ~flipped[3, 3]  # one data bit wrong
    img = np.pad(np.where(flipped, 0, 255).astype(np.uint8), 3, constant_values=255)
    img = cv2.GaussianBlur(np.kron(img, np.ones((PX, PX), np.uint8)), (0, 0), 1.0)
    assert len(tags.detect_tags(img)) == 0
    found = tags.detect_tags(img, max_hamming=2)
    assert found.ids.tolist() == [9] and found.hamming.tolist() == [1]
    assert len(tags.detect_tags(img, backend="aruco")) == 0  # exact codes only


def test_one_detector_per_process_rebuilt_only_on_new_parameters():
    canvas, _ = _canvas("tag36h11", 5, blur=1.0)
    tags.detect_tags(canvas)
    first = tags._DETECTOR
    tags.detect_tags(canvas, expected_ids=[5], min_border_px=5.0)  # filters: same detector
    assert tags._DETECTOR is first
    tags.detect_tags(canvas, quad_decimate=2.0)
    assert tags._DETECTOR is not first
    tags.detect_tags(canvas)
    assert tags._DETECTOR_KEY == ("tag36h11", 1.0, 0.0, False, 0.25)


def test_detect_rejects_bad_input():
    with pytest.raises(ValueError, match="shape \\(H, W\\)"):
        tags.detect_tags(np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(ValueError, match="unknown backend"):
        tags.detect_tags(np.zeros((10, 10), np.uint8), backend="zbar")
    assert len(tags.detect_tags(np.full((50, 50), 255, np.uint8), backend="aruco")) == 0


def _reference(txt):
    rows = []
    for line in txt.read_text().splitlines():
        numbers = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", line)]
        rows.append((int(numbers[0]), np.array(numbers[1:]).reshape(4, 2)))
    return rows


def test_realdata_matches_the_apriltag_c_library_reference(realdata):
    """With the reference's settings (quad_decimate 1, refine_edges off, up to 2 corrected
    bits) the module finds >= 95 % of the C library's detections to 0.2 px in the grid.json order,
    and nothing else."""
    images = sorted((realdata / "apriltag").glob("apriltag3_nasa_*.jpg"))
    assert len(images) == 3
    total = matched = 0
    for jpg in images:
        gray = cv2.imread(str(jpg), cv2.IMREAD_GRAYSCALE)
        reference = [
            (i, tags.apriltag_to_design(c)) for i, c in _reference(jpg.with_suffix(".txt"))
        ]
        found = tags.detect_tags(gray, quad_decimate=1.0, refine_edges=False, max_hamming=2,
                                 corner_refine="none")
        used = np.zeros(len(found), bool)
        for tag_id, corners in reference:
            total += 1
            err = np.linalg.norm(found.corners_px - corners, axis=2).max(axis=1)
            err[(found.ids != tag_id) | used] = np.inf
            if len(err) and err.min() <= 0.2:
                used[err.argmin()] = True
                matched += 1
        assert used.all(), f"{jpg.name}: detections not in the reference"
    assert total == 47
    assert matched / total >= 0.95, f"{matched}/{total}"


def _perspective_tag(rng, tag_id, size=(240, 320)):
    """A tag under a random homography, area-sampled (8 x 8), blurred and noisy, with its
    true corners (the homography applied to the black border's exact corners)."""
    src_img = tags.tag_image("tag36h11", tag_id, border_px_per_bit=20, quiet_bits=3)
    q, e = 3 * 20 - 0.5, 3 * 20 - 0.5 + 160
    src = np.array([[q, q], [e, q], [e, e], [q, e]], np.float32)
    side = rng.uniform(35, 110)
    angle = rng.uniform(0, 2 * np.pi)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    square = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * side / 2
    centre = np.array([size[1], size[0]]) / 2 + rng.uniform(-20, 20, 2)
    dst = (centre + square @ rot.T + rng.normal(0, 0.06 * side, (4, 2))).astype(np.float32)
    H = cv2.getPerspectiveTransform(src, dst)
    ss = 8  # high-resolution pixel centres: hi = ss * (px + 0.5) - 0.5
    to_hi = np.array([[ss, 0, (ss - 1) / 2], [0, ss, (ss - 1) / 2], [0, 0, 1]])
    hi = cv2.warpPerspective(src_img, to_hi @ H, (size[1] * ss, size[0] * ss),
                             flags=cv2.INTER_NEAREST, borderValue=255)
    img = cv2.resize(hi, (size[1], size[0]), interpolation=cv2.INTER_AREA)
    img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.6, 1.2))
    img = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
    return img, dst.astype(np.float64)


@pytest.mark.parametrize(
    ("backend", "refine_edges"), [("apriltag", False), ("apriltag", True), ("aruco", False)]
)
def test_line_refinement_beats_the_back_ends_own_corners(backend, refine_edges):
    """Against exact truth: blurred, noisy, perspective tags 35-110 px wide."""
    rng = np.random.default_rng(7)
    raw_err, fit_err = [], []
    for _ in range(6):
        tag_id = int(rng.integers(0, 587))
        img, truth = _perspective_tag(rng, tag_id)
        raw = tags.detect_tags(img, backend=backend, refine_edges=refine_edges,
                               corner_refine="none")
        fit = tags.detect_tags(img, backend=backend, refine_edges=refine_edges)
        assert raw.ids.tolist() == fit.ids.tolist() == [tag_id]
        raw_err.append(np.linalg.norm(raw.corners_px[0] - truth, axis=1).max())
        fit_err.append(np.linalg.norm(fit.corners_px[0] - truth, axis=1).max())
    assert np.median(fit_err) < 0.05
    assert max(fit_err) < 0.15
    assert np.median(fit_err) < 0.5 * np.median(raw_err)


def test_many_tags_at_once_equal_one_at_a_time_and_past_opencvs_map_limit():
    # All tags of an image are refined together (one image sampling): each tag's result must
    # not depend on the others (different sizes, a degenerate tag among them), and more than
    # 127 tags must not hit OpenCV's 32767-row limit for remap's maps.
    n_side, px, gap = 13, 3, 30  # 169 tags, 24-30 px each
    sheet = np.full((n_side * (8 * px + gap) + gap,) * 2, 255, np.uint8)
    truths = []
    for k in range(n_side * n_side):
        img = tags.tag_image("tag36h11", k, border_px_per_bit=px)
        oy, ox = gap + (k // n_side) * (8 * px + gap), gap + (k % n_side) * (8 * px + gap)
        sheet[oy:oy + img.shape[0], ox:ox + img.shape[1]] = img
        lo_x, lo_y, side = ox - 0.5, oy - 0.5, img.shape[0]
        truths.append([[lo_x, lo_y], [lo_x + side, lo_y], [lo_x + side, lo_y + side],
                       [lo_x, lo_y + side]])
    sheet = cv2.GaussianBlur(sheet, (0, 0), 0.8)
    rng = np.random.default_rng(3)
    start = np.array(truths) + rng.normal(0, 0.4, (len(truths), 4, 2))
    start[7] = start[7].mean(axis=0) + np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])  # 2 px
    batch = refine_corners(sheet, start, "tag36h11")
    one = np.array([refine_corners(sheet, c, "tag36h11") for c in start])
    np.testing.assert_allclose(batch, one, atol=1e-9)
    np.testing.assert_array_equal(batch[7], start[7])  # too small to refine: left alone
    good = np.delete(np.arange(len(start)), 7)
    err = np.linalg.norm(batch[good] - np.array(truths)[good], axis=2)
    assert np.median(err) < 0.1 and err.max() < 0.3  # 3 px bits, starts 0.4 px off
    found = tags.detect_tags(sheet)
    assert len(found) == n_side * n_side and sorted(found.ids.tolist()) == list(range(169))
    err = np.linalg.norm(found.corners_px - np.array(truths)[found.ids], axis=2)
    assert np.median(err) < 0.05 and err.max() < 0.3


def test_refine_corners_keeps_a_bad_start_it_cannot_fix():
    canvas, truth = _canvas("tag36h11", 5, blur=1.0)
    wild = truth + np.array([[30.0, 0], [0, 0], [0, 0], [0, 0]])
    np.testing.assert_array_equal(refine_corners(canvas, wild, "tag36h11"), wild)
    with pytest.raises(ValueError, match="shape \\(4, 2\\)"):
        refine_corners(canvas, truth[:3], "tag36h11")


@pytest.mark.slow
def test_corner_accuracy_figures_quoted_in_the_docs():
    """docs/grid-render.md's figures: 40 tags, median corner error per method (px)."""
    rng = np.random.default_rng(11)
    methods = {
        "apriltag+lines": {},
        "apriltag refine_edges": {"refine_edges": True, "corner_refine": "none"},
        "apriltag": {"corner_refine": "none"},
        "aruco+lines": {"backend": "aruco"},
        "aruco subpix": {"backend": "aruco", "corner_refine": "none"},
    }
    errors = {name: [] for name in methods}
    for _ in range(40):
        tag_id = int(rng.integers(0, 587))
        img, truth = _perspective_tag(rng, tag_id, size=(480, 640))
        for name, kw in methods.items():
            found = tags.detect_tags(img, **kw)
            if found.ids.tolist() == [tag_id]:
                errors[name].append(np.linalg.norm(found.corners_px[0] - truth, axis=1).max())
    medians = {name: float(np.median(e)) for name, e in errors.items()}
    print({name: round(m, 3) for name, m in medians.items()})
    assert all(len(e) >= 36 for e in errors.values())
    assert medians["apriltag+lines"] < 0.03 and medians["aruco+lines"] < 0.03
    assert medians["apriltag refine_edges"] > 2 * medians["apriltag+lines"]
    assert medians["aruco subpix"] > 5 * medians["aruco+lines"]


def test_regression_detector_release_does_not_abort_with_tag16h5():
    """pupil-apriltags 1.0.4 frees the families before the C detector (use-after-free): with
    tag16h5 the process aborted when the detector was replaced or at exit. Run in a child
    process, since the failure is an abort."""
    import subprocess
    import sys

    code = (
        "from hitme import tags\n"
        "for f in ['tag16h5', 'tag36h11', 'tag16h5', 'tag25h9', 'tag16h5']:\n"
        "    img = tags.tag_image(f, 3, border_px_per_bit=8, quiet_bits=2)\n"
        "    assert tags.detect_tags(img, family=f).ids.tolist() == [3]\n"
        "big = [bytearray(1000) for _ in range(20000)]\n"
        "print('ok')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-500:]
    assert done.stdout.strip() == "ok"
