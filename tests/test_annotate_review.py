"""The review of bounces by a person: decisions, the rectified views, the window, the sheet, the CLI."""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from matplotlib.backend_bases import KeyEvent, MouseEvent  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from annotate import review, review_decisions  # noqa: E402
from annotate.cli import cli  # noqa: E402
from annotate.errors import AnnotateError  # noqa: E402
from annotate.floorview import FloorView, view_bgr  # noqa: E402
from annotate.panels import collect_panels  # noqa: E402
from annotate.review_decisions import Decision, DecisionAction, apply_decisions  # noqa: E402
from annotate.review_sheet import write_sheet  # noqa: E402
from annotate.review_window import ReviewSession, WindowEnd  # noqa: E402
from hitme.camera import CameraModel  # noqa: E402
from hitme.camerafile import load_camera  # noqa: E402
from hitme.cli import run  # noqa: E402
from hitme.errors import BouncesFileError
from hitme.gridfile import load_grid  # noqa: E402
from hitme.schemas import BOUNCES_COLUMNS  # noqa: E402

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"
needs_sample = pytest.mark.skipif(not (SAMPLE / "overhead.mp4").exists(), reason="no data/sample")


def _table(n_throws: int = 2, per_throw: int = 3) -> pd.DataFrame:
    rows = []
    for th in range(1, n_throws + 1):
        for b in range(1, per_throw + 1):
            rows.append({"throw": th, "bounce": b, "t_s": 3.0 * th + 0.6 * b, "x_m": 0.5 * b,
                         "y_m": 0.3 * th, "sigma_t_s": 0.001, "sigma_x_m": 0.002,
                         "sigma_y_m": 0.003, "frame": int(30 * (3.0 * th + 0.6 * b)),
                         "confidence": 1.0, "source": "auto", "corr_tx": 0.2, "corr_ty": -0.1,
                         "corr_xy": 0.05})
    return pd.DataFrame(rows)


# --- decisions ------------------------------------------------------------------------------

def test_reject_move_add_and_renumbering():
    t = _table()
    frames = np.arange(0, 10, 1 / 30)
    out = apply_decisions(t, [
        Decision(1, 2, "reject"),
        Decision(2, 1, "move", x_m=1.25, y_m=0.61),
        Decision(2, 3, "move", t_s=8.0),
        Decision(1, None, "add", t_s=3.1, x_m=0.1, y_m=0.2),
    ], frame_times_s=frames, click_sigma_m=0.004)
    assert list(out.columns[: len(BOUNCES_COLUMNS)]) == list(BOUNCES_COLUMNS)
    assert len(out) == 6
    # Throw 1: the added bounce comes first (t 3.1), the rejected one is gone, renumbered.
    t1 = out[out.throw == 1]
    assert t1.bounce.tolist() == [1, 2, 3]
    assert t1.t_s.tolist() == pytest.approx([3.1, 3.6, 4.8])
    added = t1.iloc[0]
    assert added.source == "manual" and added.frame == 93
    assert added.sigma_x_m == added.sigma_y_m == 0.004
    assert added.sigma_t_s == pytest.approx((1 / 30) / math.sqrt(12))
    assert added.corr_tx == 0.0 and added.confidence == 1.0
    # A moved point keeps its time and its time's error bar; the moved time gets the frame's.
    moved = out[(out.throw == 2) & (out.x_m == 1.25)].iloc[0]
    assert moved.source == "manual" and moved.y_m == 0.61 and moved.t_s == pytest.approx(6.6)
    assert moved.sigma_t_s == 0.001 and moved.sigma_x_m == 0.004
    assert moved.corr_tx == moved.corr_ty == moved.corr_xy == 0.0
    retimed = out[(out.throw == 2) & (out.t_s == 8.0)].iloc[0]
    assert retimed.frame == 240 and retimed.x_m == 1.5 and retimed.sigma_x_m == 0.002
    assert retimed.sigma_t_s == pytest.approx((1 / 30) / math.sqrt(12))
    # Untouched rows are untouched.
    same = out[(out.throw == 1) & (out.t_s == 3.6)].iloc[0]
    assert same.source == "auto" and same.corr_tx == 0.2 and same.sigma_y_m == 0.003


@settings(max_examples=60, deadline=None)
@given(rejected=st.sets(st.tuples(st.integers(1, 3), st.integers(1, 4))))
def test_rejecting_removes_exactly_those_and_keeps_the_rest(rejected):
    t = _table(3, 4)
    out = apply_decisions(t, [Decision(a, b, "reject") for a, b in sorted(rejected)])
    assert len(out) == len(t) - len(rejected)
    kept = t[[(a, b) not in rejected for a, b in zip(t.throw, t.bounce, strict=True)]]
    np.testing.assert_array_equal(out.t_s.to_numpy(), kept.t_s.to_numpy())
    assert (out.source == "auto").all()
    for _, g in out.groupby("throw"):
        assert g.bounce.tolist() == list(range(1, len(g) + 1))


def test_a_table_with_a_bounce_twice_is_refused():
    t = _table()
    t.loc[1, "bounce"] = 1
    with pytest.raises(BouncesFileError, match="throw 1 bounce 1 appears more than once"):
        apply_decisions(t, [Decision(1, 1, "reject")], table_source="b.csv")


def test_a_new_time_clears_only_what_depends_on_it():
    t = _table()
    t["t_video_s"] = t.t_s + 0.001
    out = apply_decisions(t, [Decision(1, 1, "move", t_s=3.55, sigma_t_s=0.01),
                              Decision(2, 1, "move", x_m=0.55)])
    retimed = out[(out.throw == 1) & (out.bounce == 1)].iloc[0]
    assert retimed.corr_tx == retimed.corr_ty == 0.0 and retimed.corr_xy == 0.05
    assert np.isnan(retimed.t_video_s) and retimed.sigma_t_s == 0.01
    moved = out[(out.throw == 2) & (out.bounce == 1)].iloc[0]
    assert moved.corr_tx == moved.corr_xy == 0.0 and moved.corr_ty == -0.1
    assert moved.t_video_s == pytest.approx(moved.t_s + 0.001)
    assert moved.sigma_y_m == 0.003  # y was not moved: its error bar stays the fit's


def test_no_decision_is_the_identity():
    t = _table()
    pd.testing.assert_frame_equal(apply_decisions(t, []), t)


@pytest.mark.parametrize("decisions, match", [
    ([Decision(5, 1, "reject")], "does not have"),
    ([Decision(1, 1, "reject"), Decision(1, 1, "move", x_m=1.0)], "two decisions"),
    ([Decision(1, 1, "move", t_s=3.0)], "no sigma_t_s"),
])
def test_bad_decisions_name_the_source(decisions, match):
    with pytest.raises(AnnotateError, match=match) as info:
        apply_decisions(_table(), decisions, source="d.csv")
    assert "d.csv" in str(info.value)


@pytest.mark.parametrize("kwargs, match", [
    ({"action": "smudge", "bounce": 1}, "unknown action"),
    ({"action": "move", "bounce": 1}, "at least one"),
    ({"action": "add", "bounce": None, "t_s": 1.0}, "needs t_s, x_m and y_m"),
    ({"action": "reject", "bounce": None}, "needs the bounce"),
    ({"action": "move", "bounce": 1, "x_m": float("nan")}, "finite"),
    ({"action": "move", "bounce": 1, "x_m": 1.0, "sigma_xy_m": -1.0}, "positive"),
])
def test_decision_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Decision(1, **kwargs)


def test_decisions_csv_round_trip_and_errors(tmp_path):
    from hitme.fileio import write_csv_atomic

    ds = [Decision(1, 2, "reject", note="a shadow"), Decision(2, 1, "move", x_m=1.0, y_m=2.0),
          Decision(2, None, "add", t_s=7.0, x_m=0.5, y_m=0.5, sigma_t_s=0.01)]
    write_csv_atomic(tmp_path / "d.csv", review_decisions.decisions_table(ds))
    assert review_decisions.read_decisions(tmp_path / "d.csv") == ds
    (tmp_path / "bad.csv").write_text("throw,bounce,action,t_s,x_m,y_m\n1,2,move,,abc,\n")
    with pytest.raises(AnnotateError, match=r"x_m at data row 1 is not a number"):
        review_decisions.read_decisions(tmp_path / "bad.csv")
    (tmp_path / "bad2.csv").write_text("throw,bounce,action,t_s,x_m,y_m\n1,2,teleport,,,\n")
    with pytest.raises(AnnotateError, match=r"bad2.csv: data row 1: unknown action"):
        review_decisions.read_decisions(tmp_path / "bad2.csv")
    header = "throw,bounce,action,t_s,x_m,y_m\n"
    for body, match in [("2.9,1,reject,,,\n", "throw at data row 1 is not a whole number"),
                        ("2,1.5,reject,,,\n", "bounce at data row 1 is not a whole number"),
                        ("2,1,reject,,1.0,\n", "reject takes no t_s"),
                        ("2,3,add,1.0,1.0,1.0\n", "add takes no bounce number"),
                        ("2,1,move,,inf,\n", "not a finite number"),
                        (",1,reject,,,\n", "missing throw")]:
        (tmp_path / "x.csv").write_text(header + body)
        with pytest.raises(AnnotateError, match=match):
            review_decisions.read_decisions(tmp_path / "x.csv")
    (tmp_path / "none.csv").write_text(header)
    assert review_decisions.read_decisions(tmp_path / "none.csv") == []


def test_review_order_puts_the_doubtful_first():
    t = _table()
    t.loc[4, "confidence"] = 0.3
    t.loc[1, "sigma_y_m"] = 0.02
    t.loc[2, "source"] = "manual"
    t.loc[2, "confidence"] = 0.1  # a person's bounce is never flagged
    order = review.review_order(t)
    assert order[:2] == [4, 1] and sorted(order) == list(range(len(t)))
    assert review.review_order(t, only_flagged=True) == [4, 1]


# --- the rectified views --------------------------------------------------------------------

def test_bt601_conversion_of_known_colours():
    maps = (np.array([[1.5, 9.0]], np.float32), np.array([[1.5, 1.0]], np.float32))
    y = np.full((4, 4), 126, np.uint8)
    grey = view_bgr(y, np.full((2, 2), 128, np.uint8), np.full((2, 2), 128, np.uint8), maps)
    assert grey[0, 1].tolist() == [0, 0, 0]  # outside the frame
    assert grey[0, 0].tolist() == [128, 128, 128]
    # sRGB-ish yellow (230, 200, 40) in limited-range BT.601.
    r, g, b = 230, 200, 40
    yy = 16 + (65.481 * r + 128.553 * g + 24.966 * b) / 255
    cb = 128 + (-37.797 * r - 74.203 * g + 112.0 * b) / 255
    cr = 128 + (112.0 * r - 93.786 * g - 18.214 * b) / 255
    out = view_bgr(np.full((4, 4), round(yy), np.uint8), np.full((2, 2), round(cb), np.uint8),
                   np.full((2, 2), round(cr), np.uint8), maps)
    assert np.abs(out[0, 0].astype(int) - [b, g, r]).max() <= 3


def test_view_reads_plane_metres_through_a_tilted_distorted_camera():
    # Paint a disc on the plane z = h into a synthetic image through the camera model, then
    # resample: the disc must come back centred where it was painted.
    K = np.array([[900.0, 0, 640], [0, 900.0, 360], [0, 0, 1]])
    cam = CameraModel(K, np.array([-0.12, 0.03, 0.001, -0.001, 0.0]), 1280, 720,
                      rvec=np.array([2.9, 0.2, 0.1]), tvec=np.array([-1.5, 1.0, 3.2]))
    h, centre = 0.085, np.array([1.4, 1.1])
    view = FloorView(1.38, 1.13, half_m=0.2, m_per_px=0.002, z_m=h)
    mu, mv = view.maps(cam)
    pts = view.points_m()
    disc = np.hypot(pts[..., 0] - centre[0], pts[..., 1] - centre[1]) < 0.08
    img = np.full((720, 1280), 60, np.uint8)
    px = cam.project(pts[disc])
    for u, v in np.round(px).astype(int):
        if 0 <= v < 720 and 0 <= u < 1280:
            img[v, u] = 220
    img = cv2.morphologyEx(img, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    out = view_bgr(img, np.full((360, 640), 128, np.uint8), np.full((360, 640), 128, np.uint8),
                   (mu, mv))
    mask = out[..., 1] > 140
    x0, _, y0, _ = view.extent
    jj, ii = np.nonzero(mask)
    cx = x0 + (ii.mean() + 0.5) * view.m_per_px
    cy = y0 + (jj.mean() + 0.5) * view.m_per_px
    assert np.hypot(cx - centre[0], cy - centre[1]) < 0.002


@pytest.fixture(scope="module")
def sample_review():
    truth = pd.read_csv(SAMPLE / "truth_bounces.csv")
    table = truth[list(BOUNCES_COLUMNS)].copy()
    table = table.astype({c: float for c in ("sigma_t_s", "sigma_x_m", "sigma_y_m",
                                             "confidence")})
    table[["sigma_t_s", "sigma_x_m", "sigma_y_m"]] = [0.002, 0.003, 0.003]
    table.loc[4, "confidence"] = 0.5
    order = review.review_order(table)
    data = collect_panels(SAMPLE / "overhead.mp4", table, order, load_grid(SAMPLE / "grid.json"),
                          load_camera(SAMPLE / "overhead_camera.yaml"))
    return table, data


@needs_sample
def test_sample_views_put_the_printed_tags_where_grid_json_has_them():
    # A view of the floor plane (z = 0) of real decoded footage, through the camera solved
    # from its tags: the tag detector finds each tag's corners in the view where grid.json
    # puts them (the view is an exact metric map, lens distortion included).
    from annotate.rectification import rectify_tags
    from annotate.video import read_frames
    from hitme.tags import detect_tags

    spec = load_grid(SAMPLE / "grid.json")
    frame = next(iter(read_frames(SAMPLE / "overhead.mp4")))
    tags = detect_tags(frame.y, spec.family, quad_decimate=2.0)
    _, rect = rectify_tags(tags, spec, load_camera(SAMPLE / "overhead_camera.yaml"),
                           frame.y.shape[1], frame.y.shape[0], "v", leave_one_out=False)
    ids, corners = spec.tag_corners_m()
    errs = []
    for k in (0, 5, 20, 40):
        centre = corners[k].mean(axis=0)
        view = FloorView(centre[0], centre[1], half_m=0.15, m_per_px=0.002, z_m=0.0)
        grey = cv2.cvtColor(view_bgr(frame.y, frame.cb, frame.cr, view.maps(rect.camera)),
                            cv2.COLOR_BGR2GRAY)
        found = detect_tags(np.ascontiguousarray(grey[::-1]), spec.family)  # rows down
        j = list(found.ids).index(ids[k])
        pc = found.corners_px[j]
        x0, _, y0, _ = view.extent
        n = view.size_px
        xy = np.column_stack([x0 + (pc[:, 0] + 0.5) * view.m_per_px,
                              y0 + (n - 1 - pc[:, 1] + 0.5) * view.m_per_px])
        errs.append(np.hypot(*(xy - corners[k]).T))
    # Corners of this 9 mm/px footage are good to a sixth of a pixel: 1.5 mm.
    assert np.sqrt(np.mean(np.square(errs))) < 0.0012 and np.max(errs) < 0.0025


def _ball_centroid(p, k):
    """The ball's yellowness-weighted centroid in frame k of a panel's views, plane metres."""
    img = p.images[k].astype(float)
    yellow = (img[..., 2] + img[..., 1]) / 2 - img[..., 0]
    w = np.clip(yellow - np.median(yellow) - 20, 0, None)
    jj, ii = np.mgrid[0:w.shape[0], 0:w.shape[1]]
    x0, _, y0, _ = p.view.extent
    return np.array([x0 + ((w * ii).sum() / w.sum() + 0.5) * p.view.m_per_px,
                     y0 + ((w * jj).sum() / w.sum() + 0.5) * p.view.m_per_px])


@needs_sample
def test_sample_views_show_the_ball_where_the_bounce_puts_it(sample_review):
    # The nearest frame is up to half a frame from the contact: the ball has moved on and
    # risen. The dashed outline (expected_xy) must be where the ball's image is, so that a
    # click on the ball's centre, read through floor_point_from_click, is the floor point.
    # The ball is 20 px wide in this 640x480 sample, its chroma half that, lit from one
    # side: its yellowness centroid is good to a few millimetres, no better.
    table, data = sample_review
    assert data.panels[0].row == 4  # the least confident first
    to_expected, corrected, naive = [], [], []
    for p in data.panels:
        assert len(p.images) == 5 and min(abs(np.array(p.frame_times_s) - p.t_s)) < 0.017
        assert p.moving and len(p.outlines) == 5
        k = p.nearest
        c = _ball_centroid(p, k)
        to_expected.append(np.hypot(*(c - p.expected_xy[k])))
        corrected.append(np.hypot(*(np.array(p.floor_point_from_click(*c)) - [p.x_m, p.y_m])))
        naive.append(np.hypot(*(c - [p.x_m, p.y_m])))
        # The outline encloses its centre and is about a ball wide on the plane.
        o = p.outlines[k]
        span = np.ptp(o, axis=0)
        assert 0.15 < span.min() and span.max() < 0.25
    assert np.median(to_expected) < 0.008 and max(to_expected) < 0.015
    assert np.median(corrected) < 0.008 and max(corrected) < 0.015
    # Taking the ball's centre in that frame for the floor point is worse: up to 27 mm off
    # here, where the ball moved most between the contact and the frame.
    assert np.median(naive) > np.median(corrected) and max(naive) > 2 * max(corrected)


@needs_sample
def test_sheet_has_a_page_per_bounce(sample_review, tmp_path):
    _, data = sample_review
    write_sheet(tmp_path / "r.pdf", data)
    import re

    text = (tmp_path / "r.pdf").read_bytes()
    pages = re.findall(rb"/Type\s*/Page(?![a-zA-Z])", text)
    # The instruction page (with the list of bounces) and one page per bounce, no more.
    assert text.startswith(b"%PDF") and len(pages) == len(data.panels) + 1


@needs_sample
def test_sheet_pages_label_both_axes_in_metres(sample_review):
    from annotate.review_sheet import bounce_page

    _, data = sample_review
    fig = bounce_page(data.panels[0], 0, len(data.panels))
    main = fig.axes[0]
    assert main.get_ylabel() == "y (m)" and main.get_xlabel().startswith("x (m)")


def test_decisions_csv_actions_in_any_case(tmp_path):
    p = tmp_path / "d.csv"
    p.write_text("throw,bounce,action,t_s,x_m,y_m\n1,2,Reject,,,\n2,1,MOVE,,1.0,2.0\n"
                 "2,,Add,3.0,1.0,1.0\n1,3, keep ,,,\n")
    assert [d.action for d in review_decisions.read_decisions(p)] == [
        DecisionAction.REJECT, DecisionAction.MOVE, DecisionAction.ADD, DecisionAction.KEEP]


# --- the window -----------------------------------------------------------------------------

def _press(fig, key):
    fig.canvas.callbacks.process("key_press_event", KeyEvent("key_press_event", fig.canvas, key))


def _click(fig, ax, x, y, button=1):
    fig.canvas.draw()
    px, py = ax.transData.transform((x, y))
    fig.canvas.callbacks.process("button_press_event",
                                 MouseEvent("button_press_event", fig.canvas, px, py, button))


def _agg_figure():
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure(figsize=(8, 6))
    FigureCanvasAgg(fig)
    return fig


@needs_sample
def test_window_decisions_from_keys_and_clicks(sample_review, monkeypatch):
    table, data = sample_review
    import matplotlib.pyplot as plt

    monkeypatch.setattr(plt, "close", lambda fig=None: None)
    fig = _agg_figure()
    s = ReviewSession(data, fig)
    first = data.panels[0]
    k = first.nearest
    ex, ey = first.expected_xy[k]
    # A click on the ball where the automatic bounce puts it changes nothing but the source.
    _click(fig, s._main, ex, ey)
    d = s.decisions[(first.throw, first.bounce)]
    assert d.action is DecisionAction.MOVE and d.t_s is None
    assert (d.x_m, d.y_m) == pytest.approx((first.x_m, first.y_m), abs=1e-6)
    # A click 1 cm right and 2 cm down of it moves the floor point by that much.
    _click(fig, s._main, ex + 0.01, ey - 0.02)
    d = s.decisions[(first.throw, first.bounce)]
    assert d.x_m == pytest.approx(first.x_m + 0.01, abs=1e-6)
    assert d.y_m == pytest.approx(first.y_m - 0.02, abs=1e-6)
    # A small view sets the time and keeps the moved point; the nearest frame undoes it.
    j = 0 if k != 0 else 1
    _click(fig, s._small[j], first.x_m, first.y_m)
    d = s.decisions[(first.throw, first.bounce)]
    assert d.t_s == first.frame_times_s[j] and d.x_m == pytest.approx(first.x_m + 0.01, abs=1e-6)
    _click(fig, s._small[k], first.x_m, first.y_m)
    assert s.decisions[(first.throw, first.bounce)].t_s is None
    _click(fig, s._main, ex, ey, button=3)  # only the left button places points
    assert s.decisions[(first.throw, first.bounce)].x_m == pytest.approx(first.x_m + 0.01,
                                                                         abs=1e-6)
    _press(fig, "k")
    assert (first.throw, first.bounce) not in s.decisions
    _press(fig, "right")
    second = data.panels[1]
    _press(fig, "r")
    assert s.decisions[(second.throw, second.bounce)].action is DecisionAction.REJECT
    _press(fig, "r")
    assert (second.throw, second.bounce) not in s.decisions
    _press(fig, "r")
    _press(fig, "left")
    assert s.index == 0
    _press(fig, "left")
    assert s.index == len(data.panels) - 1  # wraps round
    _press(fig, "w")
    assert s.finished is WindowEnd.WRITE
    out = apply_decisions(table, s.decision_list(), frame_times_s=data.frame_times_s)
    assert len(out) == len(table) - 1


@needs_sample
def test_window_takes_over_matplotlibs_keys_and_notices_closing(sample_review):
    # pyplot's figures come with matplotlib's own key handler (p: pan, k: log x, r: home):
    # the session disconnects it, or "p" (previous bounce) would also switch on panning.
    import matplotlib.pyplot as plt

    _, data = sample_review
    fig = plt.figure(figsize=(8, 6))
    try:
        handler = fig.canvas.manager.key_press_handler_id
        s = ReviewSession(data, fig)
        assert handler not in fig.canvas.callbacks.callbacks.get("key_press_event", {})
        fig.canvas.callbacks.process("close_event", None)
        assert s.finished is WindowEnd.QUIT
    finally:
        plt.close(fig)


# --- the command ----------------------------------------------------------------------------

def _review(*args) -> int:
    return run(cli, "annotate", ["review", *map(str, args)])


@needs_sample
def test_cli_decisions_then_merge_keeps_the_persons_work(tmp_path, capsys, annotated_sample):
    bounces = tmp_path / "bounces.csv"
    shutil.copy(annotated_sample.bounces, bounces)
    solved = load_camera(annotated_sample.camera)
    assert solved.has_pose
    capsys.readouterr()
    b = pd.read_csv(bounces)
    (tmp_path / "d.csv").write_text(
        "throw,bounce,action,t_s,x_m,y_m\n"
        f"1,1,move,,{b.x_m[0] + 0.01:.4f},{b.y_m[0]:.4f}\n"
        "2,2,reject,,,\n")
    reviewed = tmp_path / "reviewed.csv"
    assert _review(bounces, "--decisions", tmp_path / "d.csv", "--video",
                   SAMPLE / "overhead.mp4", "-o", reviewed, "--json") == 0
    r = pd.read_csv(reviewed)
    assert len(r) == len(b) - 1 and (r.source == "manual").sum() == 1
    assert r.x_m[0] == pytest.approx(b.x_m[0] + 0.01, abs=1e-4)
    # Re-running the automatic pass with --merge keeps the person's row.
    assert run(cli, "annotate", ["bounces", str(SAMPLE / "overhead.mp4"), "--grid",
                                 str(SAMPLE / "grid.json"), "--camera",
                                 str(SAMPLE / "overhead_camera.yaml"), "-o", str(reviewed),
                                 "--merge"]) == 0
    m = pd.read_csv(reviewed)
    assert (m.source == "manual").sum() == 1
    assert m[m.source == "manual"].x_m.iloc[0] == pytest.approx(b.x_m[0] + 0.01, abs=1e-4)


def _fails(capsys, *args, match):
    assert _review(*args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err, err
    assert "Traceback" not in err


@needs_sample
def test_cli_bad_inputs(tmp_path, capsys):
    b = tmp_path / "b.csv"
    pd.read_csv(SAMPLE / "truth_bounces.csv")[list(BOUNCES_COLUMNS)].to_csv(b, index=False)
    out = tmp_path / "out.csv"
    v, g = SAMPLE / "overhead.mp4", SAMPLE / "grid.json"
    _fails(capsys, b, "--video", v, "--grid", g, match="missing -o")
    _fails(capsys, b, "-o", out, match="need --video and --grid")
    _fails(capsys, b, "--video", v, "--grid", g, "--sheet", tmp_path / "s.png",
           match="must end in .pdf")
    _fails(capsys, b, "--video", v, "--grid", g, "-o", b, match="must differ")
    _fails(capsys, tmp_path / "none.csv", "--decisions", b, "-o", out, match="no such file")
    (tmp_path / "d.csv").write_text("throw,bounce,action,t_s,x_m,y_m\n9,1,reject,,,\n")
    _fails(capsys, b, "--decisions", tmp_path / "d.csv", "-o", out, match="does not have")
    # The window cannot open on a machine without a display (Agg here).
    _fails(capsys, b, "--video", v, "--grid", g, "-o", out, match="no interactive display")
    bad = tmp_path / "bad.csv"
    bad.write_text(b.read_text().replace(",auto", ",robot", 1))
    _fails(capsys, bad, "--decisions", tmp_path / "d.csv", "-o", out,
           match="column source must be one of auto, manual")
    assert not out.exists()
    out.write_text("keep me")
    (tmp_path / "ok.csv").write_text("throw,bounce,action,t_s,x_m,y_m\n1,1,reject,,,\n")
    _fails(capsys, b, "--decisions", tmp_path / "ok.csv", "-o", out, match="exists")
    assert out.read_text() == "keep me"
    assert _review(b, "--decisions", tmp_path / "ok.csv", "-o", out, "--force") == 0
    assert len(pd.read_csv(out)) == len(pd.read_csv(b)) - 1


def _sample_and_no_decisions(tmp_path):
    """The sample's true bounces as a bounces.csv, and a decisions CSV with no decision."""
    b = tmp_path / "b.csv"
    pd.read_csv(SAMPLE / "truth_bounces.csv")[list(BOUNCES_COLUMNS)].to_csv(b, index=False)
    d = tmp_path / "d.csv"
    d.write_text("throw,bounce,action,t_s,x_m,y_m\n")
    return b, d


@needs_sample
def test_cli_options_that_do_not_apply_are_refused(tmp_path, capsys):
    b, d = _sample_and_no_decisions(tmp_path)
    v, g = SAMPLE / "overhead.mp4", SAMPLE / "grid.json"
    out = tmp_path / "out.csv"
    _fails(capsys, b, "--video", v, "--grid", g, "--sheet", tmp_path / "s.pdf", "-o", out,
           match="-o does not apply with --sheet")
    _fails(capsys, b, "--decisions", d, "--grid", g, "-o", out,
           match="--grid does not apply with --decisions")
    _fails(capsys, b, "--decisions", d, "--only-flagged", "-o", out,
           match="--only-flagged does not apply")
    _fails(capsys, b, "--decisions", d, "--save-decisions", tmp_path / "s.csv", "-o", out,
           match="--save-decisions does not apply")
    assert not out.exists()
    # Nothing flagged: nothing to review, nothing written.
    assert _review(b, "--video", v, "--grid", g, "--sheet", tmp_path / "s.pdf",
                   "--only-flagged") == 0
    assert "nothing to do" in capsys.readouterr().out
    assert not (tmp_path / "s.pdf").exists()
    # An empty decisions file keeps everything.
    assert _review(b, "--decisions", d, "-o", out) == 0
    assert len(pd.read_csv(out)) == len(pd.read_csv(b))


@needs_sample
def test_cli_sheet_json_is_one_document(tmp_path, capsys):
    import json

    b = tmp_path / "b.csv"
    t = pd.read_csv(SAMPLE / "truth_bounces.csv")[list(BOUNCES_COLUMNS)]
    t["confidence"] = t["confidence"].astype(float)
    t.loc[0, "confidence"] = 0.5
    t.to_csv(b, index=False)
    capsys.readouterr()
    assert _review(b, "--video", SAMPLE / "overhead.mp4", "--grid", SAMPLE / "grid.json",
                   "--sheet", tmp_path / "s.pdf", "--only-flagged", "--json") == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["reviewed"] == 1 and summary["flagged"] == 1
    assert (tmp_path / "s.pdf").read_bytes().startswith(b"%PDF")


@needs_sample
def test_rejections_survive_rerunning_the_automatic_pass(tmp_path, capsys, annotated_sample):
    # Manual edits survive re-running automatic detection: a rejected bounce is kept beside
    # the table (<name>.rejected.csv) and annotate bounces --merge honours it.
    v, g, cam = SAMPLE / "overhead.mp4", SAMPLE / "grid.json", SAMPLE / "overhead_camera.yaml"
    bounces = tmp_path / "bounces.csv"
    shutil.copy(annotated_sample.bounces, bounces)
    b = pd.read_csv(bounces)
    d = tmp_path / "d.csv"
    d.write_text("throw,bounce,action,t_s,x_m,y_m,note\n2,2,reject,,,,a shadow\n")
    reviewed = tmp_path / "reviewed.csv"
    assert _review(bounces, "--decisions", d, "-o", reviewed) == 0
    rej = pd.read_csv(review.rejections_path(reviewed))
    assert rej.t_s.tolist() == pytest.approx([b[(b.throw == 2) & (b.bounce == 2)].t_s.iloc[0]])
    assert rej.note.tolist() == ["a shadow"]
    capsys.readouterr()
    assert run(cli, "annotate", ["bounces", str(v), "--grid", str(g), "--camera", str(cam),
                                 "-o", str(reviewed), "--merge"]) == 0
    assert "left out: rejected in" in capsys.readouterr().err
    m = pd.read_csv(reviewed)
    assert len(m) == len(b) - 1
    assert np.abs(m.t_s.to_numpy()[:, None] - rej.t_s.to_numpy()[None, :]).min() > 0.1
    for _, grp in m.groupby("throw"):
        assert grp.bounce.tolist() == list(range(1, len(grp) + 1))
    # Replacing a reviewed table replaces its rejections too (none left here).
    d.write_text("throw,bounce,action,t_s,x_m,y_m\n")
    other = tmp_path / "other.csv"
    other.write_text(bounces.read_text())
    assert _review(other, "--decisions", d, "-o", reviewed, "--force") == 0
    assert len(pd.read_csv(review.rejections_path(reviewed))) == 0
    assert run(cli, "annotate", ["bounces", str(v), "--grid", str(g), "--camera", str(cam),
                                 "-o", str(reviewed), "--merge"]) == 0
    assert len(pd.read_csv(reviewed)) == len(b)
    d.write_text("throw,bounce,action,t_s,x_m,y_m,note\n2,2,reject,,,,a shadow\n")
    assert _review(bounces, "--decisions", d, "-o", reviewed, "--force") == 0
    # Reviewing the reviewed table again carries the old rejections along.
    again = tmp_path / "again.csv"
    d.write_text("throw,bounce,action,t_s,x_m,y_m\n1,1,reject,,,\n")
    assert _review(reviewed, "--decisions", d, "-o", again) == 0
    assert len(pd.read_csv(review.rejections_path(again))) == 2


# --- the motion near a contact, and the review as one call --------------------------------

def test_motion_near_a_contact_follows_the_throws_flights():
    # An independent oracle: a ball bouncing with a constant horizontal velocity, each flight
    # leaving the floor at v_z = g tau / 2 (eq. 10), evaluated by hand.
    from annotate.contact_motion import ball_centre_at, bounce_motion

    g, r = 9.81, 0.085
    t_b = np.array([1.0, 1.7, 2.25, 2.7])
    v_h = np.array([1.2, -0.4])
    xy = np.array([0.3, 2.0]) + (t_b - t_b[0])[:, None] * v_h
    table = pd.DataFrame({"throw": 1, "t_s": t_b, "x_m": xy[:, 0], "y_m": xy[:, 1]})
    table = table.iloc[[2, 0, 3, 1]].reset_index(drop=True)  # rows need not be in time order

    def truth(t):
        k = min(np.searchsorted(t_b, t, side="right") - 1, len(t_b) - 2)
        k = max(k, 0)
        tau, s = t_b[k + 1] - t_b[k], t - t_b[k]
        return np.r_[xy[0] + (t - t_b[0]) * v_h, r + 0.5 * g * tau * s - 0.5 * g * s * s]

    for row in range(len(table)):
        m = bounce_motion(table, row, r, g)
        tc = table.t_s[row]
        for dt in (-0.05, -0.017, 0.0, 0.012, 0.05):
            if t_b[0] <= tc + dt <= t_b[-1]:
                np.testing.assert_allclose(ball_centre_at(m, tc + dt), truth(tc + dt),
                                           atol=1e-12)
    # The first bounce has no flight in: it takes the one out mirrored (descending as fast as
    # it rises); its velocities are eq. 10's.
    first = bounce_motion(table, 1, r, g)
    tau = t_b[1] - t_b[0]
    np.testing.assert_allclose(first.v_out, np.r_[v_h, 0.5 * g * tau], atol=1e-12)
    np.testing.assert_allclose(first.v_in, np.r_[v_h, -0.5 * g * tau], atol=1e-12)
    np.testing.assert_allclose(ball_centre_at(first, t_b[0] - 0.03),
                               np.r_[xy[0] - 0.03 * v_h, r + 0.5 * g * tau * 0.03 - 0.5 * g * 0.03**2],
                               atol=1e-12)
    assert bounce_motion(table.iloc[[0]].reset_index(drop=True), 0, r, g) is None


def test_review_config_refuses_a_mode_without_its_files(tmp_path):
    b = tmp_path / "b.csv"
    with pytest.raises(ValueError, match="decisions mode needs a decisions file"):
        review.ReviewConfig(b, review.ReviewMode.DECISIONS)
    with pytest.raises(ValueError, match="sheet mode needs the video and the grid"):
        review.ReviewConfig(b, review.ReviewMode.SHEET, video=tmp_path / "v.mp4")
    with pytest.raises(ValueError, match="must be positive"):
        review.ReviewConfig(b, "window", video=b, grid=b, ball_diameter_m=0.0)


@needs_sample
def test_run_review_window_applies_what_the_window_decided(tmp_path, monkeypatch):
    from annotate import review_window

    b = tmp_path / "b.csv"
    t = pd.read_csv(SAMPLE / "truth_bounces.csv")[list(BOUNCES_COLUMNS)]
    t.to_csv(b, index=False)
    cfg = review.ReviewConfig(b, review.ReviewMode.WINDOW, video=SAMPLE / "overhead.mp4",
                              grid=SAMPLE / "grid.json",
                              camera=SAMPLE / "overhead_camera.yaml")
    shown = []

    def window(data, written):
        shown.append(data)
        return [Decision(2, 1, "reject", note="a shadow")], written

    monkeypatch.setattr(review_window, "run_window", lambda data: window(data, True))
    result = review.run_review(cfg)
    assert len(shown[0].panels) == len(t) and result.data is shown[0]
    assert len(result.reviewed) == len(t) - 1 and result.summary["reject"] == 1
    assert result.rejected.note.tolist() == ["a shadow"]
    # Closed without writing: the decisions come back, no table to write. Without the camera
    # file the focal length is uncertain, and the person hears so before the window opens.
    events = []
    monkeypatch.setattr(review_window, "run_window",
                        lambda data: (events.append("window"), window(data, False))[1])
    result = review.run_review(dataclasses.replace(cfg, camera=None), on_warning=events.append)
    assert result.reviewed is None and result.rejected is None and len(result.decisions) == 1
    assert any("focal length is not known" in w for w in result.warnings)
    assert events == [*result.warnings, "window"]
    # A table the decisions could not be applied to is refused before the window opens.
    t.loc[1, "bounce"] = t.loc[0, "bounce"]
    t.loc[1, "throw"] = t.loc[0, "throw"]
    t.to_csv(b, index=False)
    shown.clear()
    with pytest.raises(BouncesFileError, match="appears more than once"):
        review.run_review(cfg)
    assert not shown


@needs_sample
def test_cli_unreadable_video_is_one_line(tmp_path, capsys):
    b, d = _sample_and_no_decisions(tmp_path)
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video")
    _fails(capsys, b, "--decisions", d, "--video", junk, "-o", tmp_path / "o.csv",
           match="junk.mp4: cannot open as a video")
    _fails(capsys, b, "--video", junk, "--grid", SAMPLE / "grid.json", "--sheet",
           tmp_path / "s.pdf", match="junk.mp4: cannot open as a video")
    assert not (tmp_path / "o.csv").exists() and not (tmp_path / "s.pdf").exists()


@needs_sample
def test_cli_window_writes_what_the_window_decided(tmp_path, capsys, monkeypatch):
    # No display here: the window is stubbed by its decisions; the rest is the command's.
    import annotate.cli
    from annotate import review_window

    b, _ = _sample_and_no_decisions(tmp_path)
    made = [Decision(1, 2, "reject", note="x"), Decision(2, 1, "move", x_m=1.39, y_m=2.06)]
    monkeypatch.setattr(annotate.cli, "_check_display", lambda: None)
    out, saved = tmp_path / "out.csv", tmp_path / "saved.csv"
    args = (b, "--video", SAMPLE / "overhead.mp4", "--grid", SAMPLE / "grid.json", "--camera",
            SAMPLE / "overhead_camera.yaml", "-o", out, "--save-decisions", saved)
    monkeypatch.setattr(review_window, "run_window", lambda data: (made, False))
    capsys.readouterr()
    assert _review(*args) == 0
    assert "review closed without writing (press w to write); its decisions are in" in \
        capsys.readouterr().err
    assert not out.exists() and review_decisions.read_decisions(saved) == made
    monkeypatch.setattr(review_window, "run_window", lambda data: (made, True))
    assert _review(*args, "--force") == 0
    assert "1 rejected, 1 moved, 0 added" in capsys.readouterr().out
    r = pd.read_csv(out)
    assert len(r) == len(pd.read_csv(b)) - 1 and (r.source == "manual").sum() == 1
    assert pd.read_csv(review.rejections_path(out)).note.tolist() == ["x"]
