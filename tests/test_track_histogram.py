"""The colour model (§1.3–1.4): training, back projection, the file, the BGR/RGB trap."""

from __future__ import annotations

import numpy as np
import pytest

from track.detect import detect_ball
from track.errors import HistogramFileError, TrackError
from track.histogram import (
    BACKPROJECTION_BINS,
    CHECK_BINS,
    BallHistogram,
    chi_square,
    load_histogram,
    save_histogram,
    train_histogram,
)
from track.synthetic import YELLOW_BGR, disc_coverage, render_disc, train_on_discs, write_video
from track.video import read_frames


@pytest.fixture(scope="module")
def hist() -> BallHistogram:
    return train_on_discs()


def test_shapes_and_normalisation(hist):
    assert hist.backprojection.shape == BACKPROJECTION_BINS == (4, 20, 20)
    assert hist.check.shape == CHECK_BINS
    assert hist.backprojection.max() == pytest.approx(255.0)
    assert hist.check.sum() == pytest.approx(1.0)


def test_back_projection_matches_per_pixel_reference(hist):
    """Each pixel gets its YCrCb bin's value: checked against a plain loop with its own maths."""
    import cv2

    rng = np.random.default_rng(4)
    img = rng.integers(0, 256, (23, 31, 3), dtype=np.uint8)
    bp = hist.back_project(img)
    ycc = cv2.cvtColor(img, cv2.COLOR_BGR2YCrCb)
    table = np.rint(hist.backprojection)
    for (i, j), value in np.ndenumerate(bp):
        y, cr, cb = (int(c) for c in ycc[i, j])
        assert value == table[y * 4 // 256, cr * 20 // 256, cb * 20 // 256]


def test_opencv_calcbackproject_3d_regression(hist):
    """Why back projection uses lookup tables: OpenCV 5.1's calcBackProject returns zeros for a
    three-channel histogram. When this starts failing, OpenCV is fixed and the two must agree."""
    import cv2

    img = render_disc((64, 48), (32.0, 24.0), 12.0)
    ycc = cv2.cvtColor(img, cv2.COLOR_BGR2YCrCb)
    ours = hist.back_project(img)
    theirs = cv2.calcBackProject([ycc], [0, 1, 2], hist.backprojection, [0, 256] * 3, 1)
    assert ours.max() == 255
    if theirs.max() > 0:
        np.testing.assert_array_equal(ours, theirs)
    else:
        assert not theirs.any()


def test_training_distances_and_default_threshold(hist):
    assert len(hist.training_distances) == 4
    assert np.all(hist.training_distances < hist.check_threshold)
    red = render_disc((80, 80), (40.0, 40.0), 20.0, colour_bgr=(30, 30, 220))
    mask = disc_coverage((80, 80), (40.0, 40.0), 19.0) > 0.5
    assert hist.distance(red, mask) > hist.check_threshold


def test_chi_square_bounds():
    a = np.array([1.0, 0.0], np.float32)
    b = np.array([0.0, 1.0], np.float32)
    assert chi_square(a, a) == 0.0
    assert chi_square(a, b) == pytest.approx(4.0)
    with pytest.raises(ValueError, match="shape"):
        chi_square(a, np.ones(3, np.float32))


def test_file_round_trip(tmp_path, hist):
    path = tmp_path / "ball.npz"
    save_histogram(path, hist)
    back = load_histogram(path)
    np.testing.assert_array_equal(back.backprojection, hist.backprojection)
    np.testing.assert_allclose(back.check, hist.check)
    assert back.check_threshold == hist.check_threshold
    assert back.meta["source"] == "track.synthetic.train_on_discs"


def test_wrong_shape_file_is_rejected(tmp_path, hist):
    path = tmp_path / "bad.npz"
    np.savez(path, backprojection_ycrcb=np.ones((8, 8, 8), np.float32),
             check_hsv=hist.check, check_threshold=np.float64(1.0))
    with pytest.raises(HistogramFileError, match=r"backprojection_ycrcb has shape \(8, 8, 8\)"):
        load_histogram(path)


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(HistogramFileError, match="no such"):
        load_histogram(tmp_path / "none.npz")
    junk = tmp_path / "junk.npz"
    junk.write_text("not a zip")
    with pytest.raises(HistogramFileError, match="not a histogram file"):
        load_histogram(junk)
    partial = tmp_path / "partial.npz"
    np.savez(partial, check_hsv=np.ones(CHECK_BINS, np.float32))
    with pytest.raises(HistogramFileError, match="missing array"):
        load_histogram(partial)


def test_empty_mask_is_an_error():
    img = render_disc((40, 40), (20.0, 20.0), 10.0)
    with pytest.raises(TrackError, match="no ball pixel"):
        train_histogram([img], [np.zeros((40, 40), bool)])


# ------------------------------------------------------------------ the BGR/RGB trap (§1.3)


def test_rgb_frame_loses_the_ball(hist):
    """A frame handed over in RGB order (the paper's mistake) no longer shows the yellow ball."""
    bgr = render_disc((200, 160), (100.0, 80.0), 25.0)
    assert detect_ball(bgr, hist) is not None
    rgb = np.ascontiguousarray(bgr[..., ::-1])
    assert detect_ball(rgb, hist) is None


def test_histogram_trained_on_rgb_misses_bgr_ball():
    rgb_trained = train_histogram(
        [np.ascontiguousarray(render_disc((100, 100), (50.0, 50.0), 30.0)[..., ::-1])],
        [disc_coverage((100, 100), (50.0, 50.0), 29.0) > 0.5],
    )
    assert detect_ball(render_disc((200, 160), (100.0, 80.0), 25.0), rgb_trained) is None


def test_video_reader_returns_bgr(tmp_path):
    """PyAV's default array format is RGB; the reader must hand OpenCV BGR."""
    img = render_disc((96, 64), (48.0, 32.0), 20.0, noise=0.0)
    path = tmp_path / "one.mp4"
    write_video(path, [img, img], [0.0, 1 / 30])
    frame = next(iter(read_frames(path)))
    b, g, r = frame.image_bgr[32, 48].astype(int)
    assert abs(b - YELLOW_BGR[0]) < 25 and abs(g - YELLOW_BGR[1]) < 25 and abs(r - YELLOW_BGR[2]) < 25
    assert r > 150 > b
