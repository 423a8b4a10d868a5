"""A static camera's keyframes pooled (annotate.keyframes): the corner noise averaged, a
moved camera not pooled, and the focal length's sigma from the pooled corners."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from annotate_synth import tilted_camera

from annotate.corners import match_corners
from annotate.keyframes import add_missed_tags, keyframe_corners, missed_tags, pool_corners
from annotate.rectification import _calibrate
from hitme.gridlayout import layout_grid
from hitme.tags import TagDetections, detect_tags, tag_image


def _truth(camera):
    spec = layout_grid(4.0, 40, tag_size_m=0.16, tag_every=5)
    ids, floor = spec.tag_corners_m()
    pts = np.c_[floor.reshape(-1, 2), np.zeros(len(ids) * 4)]
    return ids, floor, camera.project(pts).reshape(-1, 4, 2)


def _keyframes(true_px, n, noise_px, rng):
    return [true_px + rng.normal(0, noise_px, true_px.shape) for _ in range(n)]


def test_pooling_n_keyframes_divides_the_corner_noise_by_sqrt_n():
    rng = np.random.default_rng(1)
    _, _, true_px = _truth(tilted_camera())
    views = _keyframes(true_px, 8, 0.05, rng)
    pooled = pool_corners(views[0], 0.0, [(2.0 * k, v) for k, v in enumerate(views[1:], 1)])
    assert pooled.pooled_t_s == (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0)
    assert pooled.not_pooled == ()
    assert np.all(pooled.counts == 8)
    one = np.sqrt(np.mean((views[0] - true_px) ** 2))
    mean = np.sqrt(np.mean((pooled.corners_px - true_px) ** 2))
    assert one == pytest.approx(0.05, rel=0.1)
    assert mean == pytest.approx(0.05 / np.sqrt(8), rel=0.15)
    # The noise of one keyframe, measured from the keyframes' differences.
    assert pooled.keyframe_noise_px == pytest.approx(0.05, rel=0.15)
    s = pooled.summary()
    assert s["pooled"] == 8
    assert s["pooled_random_noise_px"] == pytest.approx(0.05 / np.sqrt(8), rel=0.15)


def test_at_most_max_keyframes_are_pooled_and_a_covered_tag_counts_fewer():
    rng = np.random.default_rng(2)
    _, _, true_px = _truth(tilted_camera())
    views = _keyframes(true_px, 12, 0.05, rng)
    views[1][3] = np.nan  # tag 3 not refined on the second keyframe (the ball over it)
    views[2][5] += 4.0  # tag 5 far off on the third (a failed refinement)
    pooled = pool_corners(views[0], 0.0, [(float(k), v) for k, v in enumerate(views[1:], 1)],
                          max_keyframes=6)
    assert len(pooled.pooled_t_s) == 6
    assert pooled.counts[3] == 5 and pooled.counts[5] == 5 and pooled.counts[0] == 6
    assert np.abs(pooled.corners_px[5] - true_px[5]).max() < 0.15


@pytest.mark.parametrize("move", ["shift", "turn"])
def test_a_camera_that_moved_is_not_pooled_across_the_move(move):
    rng = np.random.default_rng(3)
    _, _, true_px = _truth(tilted_camera())
    views = _keyframes(true_px, 4, 0.05, rng)
    if move == "shift":  # 0.15 px: a tenth of the drift monitor's tolerance
        views[2] = views[2] + np.array([0.15, -0.05])
    else:  # turned by 0.01 degree about the image centre: 0.17 px at the image's edge
        a = np.radians(0.01)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        centre = np.array([960.0, 540.0])
        views[2] = (views[2] - centre) @ rot.T + centre
    pooled = pool_corners(views[0], 0.0, [(2.0, views[1]), (4.0, views[2]), (6.0, views[3])])
    assert pooled.pooled_t_s == (0.0, 2.0, 6.0)
    (left,) = pooled.not_pooled
    assert left["t_s"] == 4.0 and left["p_value"] < 1e-3 and left["shift_px"] > 0.05
    np.testing.assert_allclose(pooled.corners_px, (views[0] + views[1] + views[3]) / 3)


def test_keyframes_mostly_copied_by_the_video_coder_are_pooled():
    """Most corners identical to the first keyframe's (static blocks copied), a few with
    independent noise: no move, whatever the mixture."""
    rng = np.random.default_rng(4)
    _, _, true_px = _truth(tilted_camera())
    first = true_px + rng.normal(0, 0.05, true_px.shape)
    later = []
    for k in range(3):
        c = first.copy()
        fresh = rng.random(len(c)) < 0.3
        c[fresh] = true_px[fresh] + rng.normal(0, 0.05, c[fresh].shape)
        later.append((2.0 * (k + 1), c))
    pooled = pool_corners(first, 0.0, later)
    assert len(pooled.pooled_t_s) == 4 and pooled.not_pooled == ()


def test_the_focal_length_sigma_from_pooled_keyframes_shrinks_with_the_noise_and_covers():
    """Repeated views from one pose: sigma_f of the tags shrinks as the corner noise does
    (1/sqrt(n)), never more (no geometric diversity added), and still covers the errors."""
    cam = tilted_camera(dist=(-0.12, 0.04, 0.0008, -0.0006, 0.0))
    ids, floor, true_px = _truth(cam)
    ratio, z = [], []
    for seed in range(6):
        rng = np.random.default_rng(10 + seed)
        views = _keyframes(true_px, 4, 0.1, rng)
        pooled = pool_corners(views[0], 0.0, [(float(k), v) for k, v in enumerate(views[1:], 1)])
        one = _calibrate(match_corners(ids, views[0], ids, floor), 1920, 1080)
        four = _calibrate(match_corners(ids, pooled.corners_px, ids, floor), 1920, 1080)
        ratio.append(four[2] / one[2])
        z.append((four[0][0, 0] - 1000.0) / four[2])
    assert np.median(ratio) == pytest.approx(0.5, rel=0.15)
    assert np.sqrt(np.mean(np.square(z))) < 1.6  # about 1 when sigma_f is right
    assert np.all(np.abs(z) < 3)


def test_keyframe_corners_refines_the_first_keyframes_tags_and_marks_lost_ones():
    img = np.full((200, 400), 255, np.uint8)
    tag = tag_image("tag36h11", 3, border_px_per_bit=8, quiet_bits=1)
    img[20:20 + tag.shape[0], 30:30 + tag.shape[1]] = tag
    img[20:20 + tag.shape[0], 250:250 + tag.shape[1]] = tag_image(
        "tag36h11", 4, border_px_per_bit=8, quiet_bits=1)
    img = cv2.GaussianBlur(img, (5, 5), 1.0)
    ref = detect_tags(img, "tag36h11")
    assert ref.ids.tolist() == [3, 4]
    later = img.copy()
    later[:, 200:] = 255  # tag 4 covered
    c = keyframe_corners(later, ref.corners_px, "tag36h11")
    assert np.abs(c[0] - ref.corners_px[0]).max() < 0.05
    assert np.all(np.isnan(c[1]))


def _tags_image(ids):
    img = np.full((200, 640), 255, np.uint8)
    for k, i in enumerate(ids):
        tag = tag_image("tag36h11", i, border_px_per_bit=8, quiet_bits=1)
        img[20:20 + tag.shape[0], 30 + 200 * k:30 + 200 * k + tag.shape[1]] = tag
    return cv2.GaussianBlur(img, (5, 5), 1.0)


def test_a_grid_tag_the_first_keyframe_missed_is_detected_later_and_added(monkeypatch):
    img = _tags_image([3, 4, 5])
    all_found = detect_tags(img, "tag36h11")
    assert all_found.ids.tolist() == [3, 4, 5]
    first = TagDetections(all_found.ids[:2], all_found.corners_px[:2],
                          all_found.decision_margin[:2], all_found.hamming[:2])
    later = missed_tags(img, first.ids, np.array([3, 4, 5, 6]), "tag36h11")
    assert later.ids.tolist() == [5]  # only the missing grid tags are looked for
    np.testing.assert_allclose(later.corners_px[0], all_found.corners_px[2], atol=1e-9)
    shifted = TagDetections(later.ids, later.corners_px + 0.2, later.decision_margin - 1.0,
                            later.hamming + 1)
    stray = TagDetections(np.array([4]), first.corners_px[1:] + 5.0, np.ones(1),
                          np.zeros(1, np.int64))  # a tag the first keyframe had: ignored
    pooled = first.corners_px - 0.01
    mean, added = add_missed_tags(first, pooled, [later, shifted, stray])
    assert added == (5,)
    assert mean.ids.tolist() == [3, 4, 5]
    np.testing.assert_allclose(mean.corners_px[:2], pooled)
    np.testing.assert_allclose(mean.corners_px[2], later.corners_px[0] + 0.1)
    assert mean.decision_margin[2] == later.decision_margin[0] - 1.0
    assert mean.hamming[2] == 1
    # A detection far from the tag's others (a failed one) and an id found twice on one
    # keyframe are left out.
    far = TagDetections(later.ids, later.corners_px + 4.0, later.decision_margin,
                        later.hamming)
    twice = TagDetections(np.array([5, 5]), np.concatenate([later.corners_px] * 2) + 0.3,
                          np.ones(2), np.zeros(2, np.int64))
    mean, added = add_missed_tags(first, pooled, [later, shifted, far, twice])
    assert added == (5,)
    np.testing.assert_allclose(mean.corners_px[2], later.corners_px[0] + 0.1)
    # Two keyframes 3 px apart (more than 2 GROSS_PX): neither is near their median, so the
    # tag has no consistent place and is not added (this raised a ValueError before).
    mean, added = add_missed_tags(first, pooled, [later, TagDetections(
        later.ids, later.corners_px + 3.0, later.decision_margin, later.hamming)])
    assert added == () and mean.ids.tolist() == [3, 4]
    # Nothing missing: no detection is run at all.
    monkeypatch.setattr("annotate.keyframes.detect_tags", lambda *a, **k: 1 / 0)
    assert len(missed_tags(img, all_found.ids, np.array([3, 4, 5]), "tag36h11")) == 0
    same, none = add_missed_tags(first, first.corners_px, [])
    assert none == () and same.ids.tolist() == [3, 4]


def test_without_a_camera_file_a_tag_hidden_on_the_first_keyframe_is_calibrated_from(
        tmp_path, monkeypatch, capsys):
    """The sample with one tag taken out of the first keyframe's detections (the thrower
    standing on it): the later keyframes find it, the calibration uses it."""
    import json

    from clitools import invoke
    from conftest import SAMPLE

    import annotate.pipeline as pipeline

    if not (SAMPLE / "overhead.mp4").exists():
        pytest.skip("no data/sample")
    real = pipeline.detect_tags
    hidden = {}

    def first_without_one(y, *args, **kwargs):
        found = real(y, *args, **kwargs)
        hidden.setdefault("id", int(found.ids[len(found) // 2]))
        keep = found.ids != hidden["id"]
        return TagDetections(found.ids[keep], found.corners_px[keep],
                             found.decision_margin[keep], found.hamming[keep])

    monkeypatch.setattr(pipeline, "detect_tags", first_without_one)
    result = invoke("annotate", ["bounces", SAMPLE / "overhead.mp4", "--grid",
                                 SAMPLE / "grid.json", "-o", tmp_path / "b.csv", "--json"],
                    capsys)
    assert result.code == 0
    rect = json.loads(result.out)["rectification"]
    assert rect["keyframes"]["tags_added"] == [hidden["id"]]
    assert rect["keyframes"]["pooled"] >= 3
    n_grid = len(json.loads((SAMPLE / "grid.json").read_text())["tags"])
    assert rect["tags"] == n_grid
