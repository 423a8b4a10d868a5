"""``grid survey``: where the tags of a laid grid lie (issue 15)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from clitools import assert_refused, assert_schema, invoke, snapshot

from grid.survey import SurveyViews, parse_tape, survey_grid
from hitme.camera import CameraModel
from hitme.gridlayout import layout_grid
from simulate.cameras import look_at_rotation

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"


def _camera(centre, look_at=(1.5, 1.5, 0.0)):
    K = np.array([[900.0, 0, 639.5], [0, 900, 479.5], [0, 0, 1]])  # noqa: N806
    R = look_at_rotation(np.asarray(centre, float), np.asarray(look_at, float))  # noqa: N806
    rvec = cv2.Rodrigues(R)[0].ravel()
    return CameraModel(K, np.array([-0.1, 0.02, 0, 0, 0]), 1280, 960, rvec,
                       -R @ np.asarray(centre, float))


def _laid(spec, rng):
    """Every tag moved by about 2 mm and turned by about 0.05 degrees: (corners, d, turn)."""
    _, corners = spec.tag_corners_m()
    centres = corners.mean(axis=1)
    d = rng.normal(0, 0.002, (len(corners), 2))
    th = np.radians(rng.normal(0, 0.05, len(corners)))
    c, s = np.cos(th), np.sin(th)
    rel = corners - centres[:, None]
    turned = np.stack([c[:, None] * rel[..., 0] - s[:, None] * rel[..., 1],
                       s[:, None] * rel[..., 0] + c[:, None] * rel[..., 1]], axis=-1)
    return centres[:, None] + turned + d[:, None], d, th


def _views(spec, laid, cameras, rng, noise_px=0.03):
    ids = spec.tag_corners_m()[0]
    views = SurveyViews([], [], [])
    for cam in cameras:
        px = cam.project(np.c_[laid.reshape(-1, 2), np.zeros(laid.size // 2)])
        px = px.reshape(-1, 4, 2) + rng.normal(0, noise_px, (len(ids), 4, 2))
        views.ids.append(ids)
        views.corners_px.append(px)
    return views


def _rigid_removed(d):
    """Offsets with their mean and mean turn about the centroid removed (the gauge)."""
    return d - d.mean(axis=0)


def test_survey_recovers_known_offsets_and_states_honest_sigmas():
    rng = np.random.default_rng(4)
    spec = layout_grid(3.0, 30, tag_size_m=0.2, tag_every=5)
    laid, d_true, th_true = _laid(spec, rng)
    cams = [_camera((1.5 + dx, 1.4 + dy, 3.2)) for dx, dy in ((0, 0), (0.3, -0.2), (-0.3, 0.2))]
    result = survey_grid(spec, cams[0], _views(spec, laid, cams, rng))
    assert result.n_views == 3 and len(result.ids) == 48
    centres = spec.tag_corners_m()[1].mean(axis=1)
    # the truth in the survey's gauge: the best rigid motion onto the nominal centres removed
    ct = centres - centres.mean(axis=0)
    true = _rigid_removed(d_true)
    w = np.sum(ct[:, 0] * true[:, 1] - ct[:, 1] * true[:, 0]) / np.sum(ct**2)
    true = true - w * np.c_[-ct[:, 1], ct[:, 0]]
    err = result.displacement_m - true
    # measured: 0.05 mm RMS for 2 mm offsets (2.8 mm RMS)
    assert 1e3 * np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.1
    turn_err = np.degrees(result.offsets[:, 2] - th_true)
    assert np.abs(turn_err.mean()) < 0.05  # the common turn is the gauge's
    z_turn = np.radians(turn_err - turn_err.mean()) / result.sigma_turn_rad
    assert 0.5 < np.sqrt(np.mean(z_turn**2)) < 1.5  # turns to their sigma (0.01-0.02 deg)
    z = err / result.sigma_m
    assert 0.6 < np.sqrt(np.mean(z**2)) < 1.5  # sigmas that cover the errors
    assert result.rms_px == pytest.approx(0.03, rel=0.2)
    laid_spec = result.laid
    moved = laid_spec.tag(7).centre_m - spec.tag(7).centre_m
    np.testing.assert_allclose(laid_spec.tag(7).extra["displacement_m"], moved, atol=1e-12)


def test_a_tape_measure_fixes_the_scale_of_a_stretched_layout():
    rng = np.random.default_rng(5)
    spec = layout_grid(3.0, 30, tag_size_m=0.2, tag_every=5)
    ids, corners = spec.tag_corners_m()
    stretched = 1.002 * corners  # the paper stretched by 0.2 %, tags and all
    cams = [_camera((1.5, 1.4, 3.2)), _camera((1.8, 1.2, 3.2))]
    views = _views(spec, stretched, cams, rng)
    plain = survey_grid(spec, cams[0], views)
    assert plain.scale == 1.0  # without a tape the printed tags set the scale
    c = stretched.mean(axis=1)
    a, b = 0, len(ids) - 1
    tape = parse_tape(f"{ids[a]},{ids[b]},{np.linalg.norm(c[a] - c[b]):.6f}")
    taped = survey_grid(spec, cams[0], views, (tape,), tape_sigma_m=0.0002)
    assert taped.scale == pytest.approx(1.002, abs=2e-4)
    assert 0 < taped.sigma_scale < 1e-3  # measured 4.6e-4: one tape leaves radial offsets free


@pytest.mark.parametrize(("text", "message"), [
    ("1,2", "is not ID_A,ID_B,METRES"), ("3,3,1.0", "to itself"), ("1,2,-1", "must be > 0"),
    ("1,2,2500", "looks like millimetres"),
])
def test_parse_tape_refuses(text, message):
    with pytest.raises(ValueError, match=message):
        parse_tape(text)


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    """The sample's first overhead frame as a PNG, a blank image and a half-size one."""
    folder = tmp_path_factory.mktemp("views")
    ok, frame = cv2.VideoCapture(str(SAMPLE / "overhead.mp4")).read()
    assert ok
    cv2.imwrite(str(folder / "view1.png"), frame)
    cv2.imwrite(str(folder / "blank.png"), np.full_like(frame, 200))
    cv2.imwrite(str(folder / "small.png"), frame[::2, ::2])
    return folder


def _rolled_grid(folder):
    doc = json.loads((SAMPLE / "grid.json").read_text())
    for t in doc["tags"]:
        t["corners_m"] = t["corners_m"][1:] + t["corners_m"][:1]
    path = folder / "rolled.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(("case", "names"), [
    ("tape format", ("--tape", "is not ID_A,ID_B,METRES")),
    ("tape unseen", ("--tape 0,999,1", "tag 999 is not seen")),
    ("output is the grid", ("-o", "is also --grid (an input of this command)")),
    ("output exists", ("laid.json", "exists")),
    ("blank", ("1 image(s)", "no view shows 4 or more")),
    ("wrong size", ("overhead_camera.yaml", "640x480", "320x240")),
    ("rolled corners", ("rolled.json", "start one corner late")),
    ("bad paper", ("--paper", "is not a4")),
    ("sheet sigma", ("--sheet-sigma-mm", "0")),
    ("sheet sigma with free tags", ("--sheet-sigma-mm", "--free-tags")),
])
def test_grid_survey_refuses_in_one_line_and_writes_nothing(frames, tmp_path, capsys, case,
                                                            names):
    grid, out = SAMPLE / "grid.json", tmp_path / "laid.json"
    views = [frames / "view1.png"]
    extra: list = []
    if case == "tape format":
        extra = ["--tape", "0,1"]
    elif case == "tape unseen":
        extra = ["--tape", "0,999,1"]
    elif case == "output is the grid":
        out = grid
    elif case == "output exists":
        out.write_text("{}")
    elif case == "blank":
        views = [frames / "blank.png"]
    elif case == "wrong size":
        views = [frames / "small.png"]
    elif case == "rolled corners":
        grid = _rolled_grid(tmp_path)
    elif case == "bad paper":
        extra = ["--paper", "b5"]
    elif case == "sheet sigma":
        extra = ["--sheet-sigma-mm", "0"]
    elif case == "sheet sigma with free tags":
        extra = ["--sheet-sigma-mm", "0.2", "--free-tags"]
    before = snapshot(tmp_path, frames, SAMPLE)
    result = invoke("grid", ["survey", *views, "--grid", grid, "--camera",
                             SAMPLE / "overhead_camera.yaml", "-o", out, *extra], capsys)
    assert_refused(result, *names, before=before, folders=(tmp_path, frames, SAMPLE))


def test_grid_survey_of_the_perfect_sample_finds_nothing_to_move(frames, tmp_path, capsys):
    out = tmp_path / "laid.json"
    result = invoke("grid", ["survey", frames / "view1.png", "--grid", SAMPLE / "grid.json",
                             "--camera", SAMPLE / "overhead_camera.yaml", "-o", out,
                             "--plot", tmp_path / "survey.png", "--json"], capsys)
    assert result.code == 0, result.err
    s = json.loads(result.out)
    assert_schema("grid-survey", s)
    assert s["tags"] == 48 and s["tags_off"] == [] and s["views"] == 1
    worst = max(t["mm"] for t in s["all_tags"])
    assert worst < 1.0  # measured: 0.61 mm, one 640x480 frame at 5 mm per pixel
    doc = json.loads(out.read_text())
    assert doc["survey"]["views"] == 1 and doc["tag_size_m"] == 0.2
    assert all(t["surveyed"] and len(t["sigma_m"]) == 2 for t in doc["tags"])
    assert (tmp_path / "survey.png").stat().st_size > 10_000


def _static_views(spec, laid, cam, rng, n_views=20, static_px=0.03, fresh_px=0.005, warp=0.0):
    """``n_views`` keyframes of one fixed camera: each corner's detection error is mostly its
    own and the same in every view (``static_px``), a little fresh noise in each; ``warp``
    scales every tag's image about its centre by ``1 + warp * u``, ``u`` the tag centre's
    offset from the image centre over the half-width (a size bias across the view)."""
    ids = spec.tag_corners_m()[0]
    px = cam.project(np.c_[laid.reshape(-1, 2), np.zeros(laid.size // 2)]).reshape(-1, 4, 2)
    centre = px.mean(axis=1, keepdims=True)
    u = (centre[..., 0] - cam.width / 2) / (cam.width / 2)
    px = centre + (px - centre) * (1 + warp * u[..., None])
    static = rng.normal(0, static_px, px.shape)
    views = SurveyViews([], [], [])
    for _ in range(n_views):
        views.ids.append(ids)
        views.corners_px.append(px + static + rng.normal(0, fresh_px, px.shape))
    return views


def test_keyframes_of_one_camera_do_not_average_their_shared_corner_errors(monkeypatch):
    """20 keyframes of a fixed camera repeat the same corner errors: the sigmas are those of
    one view (they were 1/sqrt(20) of it, rms z 4.3 on simulated footage)."""
    import grid.survey as survey

    monkeypatch.setattr(survey, "WARP_BIAS_PX", 0.0)  # the noise term alone
    z = []
    for seed in range(3):
        rng = np.random.default_rng(10 + seed)
        spec = layout_grid(3.0, 30, tag_size_m=0.2, tag_every=5)
        laid, d_true, _ = _laid(spec, rng)
        cam = _camera((1.5, 1.4, 3.2))
        result = survey_grid(spec, cam, _static_views(spec, laid, cam, rng))
        centres = spec.tag_corners_m()[1].mean(axis=1)
        z.append((result.displacement_m - _in_gauge_similarity(d_true, centres)) / result.sigma_m)
    rms = np.sqrt(np.mean(np.concatenate(z) ** 2))
    assert 0.6 < rms < 1.5


def test_a_size_bias_across_one_cameras_view_is_inside_the_sigmas(monkeypatch):
    """Tags imaged 0.05 % larger per half-width to the right (a detector bias that changes
    across the view, about what the simulated footage shows) warp the surveyed layout; the
    warp allowance keeps the errors within 2 sigma, and the fit's sigmas alone do not."""
    import grid.survey as survey

    rng = np.random.default_rng(21)
    spec = layout_grid(3.0, 30, tag_size_m=0.2, tag_every=5)
    laid, d_true, _ = _laid(spec, rng)
    cam = _camera((1.5, 1.4, 3.2))
    views = _static_views(spec, laid, cam, rng, static_px=0.01, warp=0.0005)
    centres = spec.tag_corners_m()[1].mean(axis=1)
    result = survey_grid(spec, cam, views)
    err = result.displacement_m - _in_gauge_similarity(d_true, centres)
    assert 1e3 * np.sqrt(np.mean(np.sum(err**2, axis=1))) > 0.1  # the warp is there
    assert np.mean(np.abs(err / result.sigma_m) < 2) > 0.9
    monkeypatch.setattr(survey, "WARP_BIAS_PX", 0.0)
    bare = survey_grid(spec, cam, views)
    assert np.mean(np.abs(err / bare.sigma_m) < 2) < 0.8


def _in_gauge_similarity(d, centres):
    """Offsets with the survey's gauge (mean shift, turn, expansion) removed."""
    x, y = (centres - centres.mean(axis=0)).T
    fields = [(np.ones_like(x), 0 * x), (0 * x, np.ones_like(x)), (-y, x), (x, y)]
    M = np.array([np.c_[u, v].ravel() for u, v in fields]).T  # noqa: N806
    return d - (M @ np.linalg.lstsq(M, d.ravel(), rcond=None)[0]).reshape(-1, 2)


def _strips(spec, rng, stretch=(0.001, 0.003)):
    """The grid laid as 0.9 m wide strips along y, each shifted (2 mm), turned (0.03 deg) and
    stretched about its centre as one piece: (tag id -> strip, laid corners, true offsets,
    the strips' stretch)."""
    ids, corners = spec.tag_corners_m()
    centres = corners.mean(axis=1)
    strip = (centres[:, 0] // 0.9).astype(int)
    laid, stretch_of = corners.copy(), {}
    for g in np.unique(strip):
        sel = strip == g
        c = centres[sel].mean(axis=0)
        th, s = np.radians(rng.normal(0, 0.03)), rng.uniform(*stretch)
        R = (1 + s) * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])  # noqa: N806
        laid[sel] = c + (corners[sel] - c) @ R.T + rng.normal(0, 0.002, 2)
        stretch_of[int(g)] = s
    groups = {int(i): int(g) for i, g in zip(ids, strip, strict=True)}
    return groups, laid, laid.mean(axis=1) - centres, stretch_of


def _side_m(spec, i):
    c = spec.tag(int(i)).corners_m
    return float(np.mean(np.linalg.norm(c - np.roll(c, 1, axis=0), axis=1)))


@pytest.mark.parametrize("sheet_sigma_m", [None, 1e-4])
def test_each_strips_print_scale_is_fitted_and_the_layout_recovered_exactly(sheet_sigma_m):
    """Strips stretched by 0.1-0.3 % each, seen exactly by one camera: the printed size read
    the strips' different stretch as a tilt of the floor (the layout warped, 0.3 mm here); a
    print scale per strip recovers the layout and the stretches' differences to ~0, with the
    tags free or held to their strips."""
    rng = np.random.default_rng(8)
    spec = layout_grid(3.0, 30, tag_size_m=0.2, tag_every=5)
    groups, laid, d_true, stretch = _strips(spec, rng)
    cam = _camera((1.5, 1.4, 3.2))
    views = _static_views(spec, laid, cam, rng, n_views=1, static_px=0.0, fresh_px=0.0)
    centres = spec.tag_corners_m()[1].mean(axis=1)
    true = _in_gauge_similarity(d_true, centres)

    def rms_mm(result):
        return 1e3 * np.sqrt(np.mean(np.sum((result.displacement_m - true) ** 2, axis=1)))

    assert rms_mm(survey_grid(spec, cam, views)) > 0.2  # measured 0.32 mm
    result = survey_grid(spec, cam, views, print_groups=groups, sheet_sigma_m=sheet_sigma_m)
    assert rms_mm(result) < 0.005  # the gauge's linearisation only
    side = {g: np.mean([_side_m(result.laid, i) for i, h in groups.items() if h == g])
            for g in stretch}
    for g in stretch:  # the stretches' differences (their common part is the gauge's)
        assert side[g] / side[0] == pytest.approx((1 + stretch[g]) / (1 + stretch[0]), abs=2e-6)


def test_tags_held_to_their_strips_are_surveyed_better_from_one_camera_with_honest_sigmas():
    """One fixed camera, corner errors of 0.02 px that repeat on every keyframe: with the
    tags free the floor's tilt is left to the tags' sizes inside each strip; held to their
    strips (0.1 mm) the strips' own perspective shows it, and the sigmas still cover."""
    rng = np.random.default_rng(30)
    spec = layout_grid(3.0, 30, tag_size_m=0.2, tag_every=5)
    groups, laid, d_true, _ = _strips(spec, rng)
    cam = _camera((1.5, 1.4, 3.2))
    views = _static_views(spec, laid, cam, rng, n_views=2, static_px=0.02, fresh_px=0.003)
    true = _in_gauge_similarity(d_true, spec.tag_corners_m()[1].mean(axis=1))
    rms_mm, err = {}, None
    for sigma in (None, 1e-4):
        result = survey_grid(spec, cam, views, print_groups=groups, sheet_sigma_m=sigma)
        err = result.displacement_m - true
        rms_mm[sigma] = 1e3 * np.sqrt(np.mean(np.sum(err**2, axis=1)))
    assert rms_mm[1e-4] < 0.9 * rms_mm[None]  # measured 0.055 against 0.068 mm
    z = err / result.sigma_m
    assert np.mean(np.abs(z) < 2) >= 0.9  # measured 0.97
    assert 0.5 < np.sqrt(np.mean(z**2)) < 1.2  # neither over-confident nor hugely cautious
    # A sheet prior needs every tag's sheet: one left out would be held to the others.
    partial = {i: g for i, g in groups.items() if i != next(iter(groups))}
    for pg in (None, partial):
        with pytest.raises(ValueError, match="print_groups"):
            survey_grid(spec, cam, views, print_groups=pg, sheet_sigma_m=1e-4)


def test_tags_held_to_the_wrong_strips_are_flagged():
    """Strips 0.9 m wide surveyed as if printed on 0.6 m: the tags lie far from where those
    strips would put them, and the CLI's warning says so (the right strips: no warning)."""
    from grid.survey_cli import _sheet_warnings

    rng = np.random.default_rng(12)
    spec = layout_grid(3.0, 30, tag_size_m=0.2, tag_every=5)
    groups, laid, _, _ = _strips(spec, rng)
    cam = _camera((1.5, 1.4, 3.2))
    views = _static_views(spec, laid, cam, rng, n_views=1, static_px=0.01, fresh_px=0.0)
    wrong = {i: int(spec.tag(i).centre_m[0] // 0.6) for i in groups}
    right = survey_grid(spec, cam, views, print_groups=groups, sheet_sigma_m=1e-4)
    bad = survey_grid(spec, cam, views, print_groups=wrong, sheet_sigma_m=1e-4)
    assert 1e3 * right.sheet_rms_m < 0.1 < 0.3 < 1e3 * bad.sheet_rms_m
    assert _sheet_warnings(right, "roll:0.914", 0.1) == []
    (message,) = _sheet_warnings(bad, "roll:0.61", 0.1)
    assert "from where their strips or pages of --paper roll:0.61 put them" in message
