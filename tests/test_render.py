"""grid render: pages rasterised and detected, the floor texture, the command line."""

from __future__ import annotations

import io
import json
import re
import shutil
import subprocess

import cv2
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from grid.floor import floor_texture, floor_to_texture_px, texture_px_to_floor
from grid.render import (
    INCH_M,
    LABEL_BAND_M,
    SCALE_BAR_M,
    floor_to_page_px,
    page_figure,
    parse_paper,
    plan_pages,
)
from grid.render_cli import render
from hitme import tags
from hitme.cli import run
from hitme.gridfile import load_grid
from hitme.gridlayout import layout_grid

DPI = 127  # 0.2 mm per pixel: A4 is a whole number of pixels (1050 x 1485)


def _rasterise(fig, dpi=DPI):
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    rgb = cv2.imdecode(np.frombuffer(buf.getvalue(), np.uint8), cv2.IMREAD_GRAYSCALE)
    return rgb


@pytest.fixture(scope="module")
def small_grid():
    return layout_grid(0.5, 5, tag_size_m=0.05, tag_every=2)


def test_page_plan_covers_the_floor_with_overlap(small_grid):
    pages = plan_pages(small_grid, parse_paper("a4"), margin_m=0.01, overlap_m=0.02)
    w, h = pages[0].window_m[2:]
    assert {(p.paper_w_m, p.paper_h_m) for p in pages} == {(pages[0].paper_w_m,
                                                           pages[0].paper_h_m)}
    assert w == pytest.approx(pages[0].paper_w_m - 0.02)
    assert h == pytest.approx(pages[0].paper_h_m - 0.02 - LABEL_BAND_M)
    xs = sorted({p.window_m[0] for p in pages})
    assert np.diff(xs) == pytest.approx(w - 0.02)  # neighbours share 2 cm
    assert xs[0] <= 0 and xs[-1] + w >= 0.5
    ys = sorted({p.window_m[1] for p in pages})
    assert ys[0] <= 0 and ys[-1] + h >= 0.5
    # each alignment mark of a page is also a mark of its right neighbour
    first = next(p for p in pages if p.row == 1 and p.col == 1)
    right = next(p for p in pages if p.row == 1 and p.col == 2)
    shared = {tuple(np.round(m, 9)) for m in first.alignment_marks_m()}
    assert len(shared & {tuple(np.round(m, 9)) for m in right.alignment_marks_m()}) == 2


def test_page_smaller_than_a_tag_is_a_layout_error(small_grid):
    from grid.errors import LayoutError

    big = layout_grid(4.0, 10, tag_size_m=0.3, tag_every=5)
    with pytest.raises(LayoutError, match="smaller than one tag"):
        plan_pages(big, parse_paper("a4"))
    plan_pages(big, parse_paper("roll:0.914"))


@pytest.mark.parametrize("backend", tags.BACKENDS)
def test_rasterised_pages_map_onto_grid_json(small_grid, backend):
    """Every tag on every page is found, in order, where grid.json and the page layout say."""
    pages = plan_pages(small_grid, parse_paper("a4"))
    ids, corners_m = small_grid.tag_corners_m()
    seen = set()
    worst_fit = worst_layout = 0.0
    for page in pages:
        gray = _rasterise(page_figure(small_grid, page))
        assert gray.shape == (round(page.paper_h_m / INCH_M * DPI),
                              round(page.paper_w_m / INCH_M * DPI))
        x0, y0, w, h = page.window_m
        bit = 0.05 / 8
        whole = [
            k for k, c in enumerate(corners_m)
            if (c[:, 0] > x0 + bit).all() and (c[:, 0] < x0 + w - bit).all()
            and (c[:, 1] > y0 + bit).all() and (c[:, 1] < y0 + h - bit).all()
        ]
        found = tags.detect_tags(gray, backend=backend, expected_ids=ids)
        assert sorted(found.ids.tolist()) == sorted(ids[whole].tolist()), page.label
        if len(found) == 0:
            continue
        seen |= set(found.ids.tolist())
        floor = np.concatenate([corners_m[ids == i][0] for i in found.ids])
        px = found.corners_px.reshape(-1, 2)
        H, _ = cv2.findHomography(floor, px, 0)
        fitted = cv2.perspectiveTransform(floor[None], H)[0]
        worst_fit = max(worst_fit, float(np.linalg.norm(fitted - px, axis=1).max()))
        expected = floor_to_page_px(page, floor, DPI)
        worst_layout = max(worst_layout, float(np.linalg.norm(expected - px, axis=1).max()))
    assert seen == set(ids.tolist())
    # measured: 0.003 px for both back ends (0.2 mm pixels)
    assert worst_fit < 0.05
    assert worst_layout < 0.05


def test_scale_bar_is_ten_centimetres(small_grid):
    page = plan_pages(small_grid, parse_paper("a4"))[0]
    dpi = 254  # 0.1 mm per pixel
    gray = _rasterise(page_figure(small_grid, page), dpi)
    # the bar is 1.5 mm thick, 3 mm above the page's floor band bottom
    row = round((page.paper_h_m - page.origin_on_paper_m[1] + LABEL_BAND_M - 0.00375)
                / INCH_M * dpi)
    dark = np.flatnonzero(gray[row] < 128)
    length_px = dark.max() - dark.min() + 1
    assert length_px == pytest.approx(SCALE_BAR_M / INCH_M * dpi, abs=2)


def test_floor_texture_convention_is_exact():
    spec = layout_grid(1.0, 10, tag_size_m=0.12, tag_every=5)
    img, p = floor_texture(spec, 301.3)
    assert img.shape == (302, 302, 3) and p == 302.0
    np.testing.assert_allclose(
        texture_px_to_floor(floor_to_texture_px([[0.3, 0.7]], 1.0, p), 1.0, p), [[0.3, 0.7]]
    )
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    ids, corners_m = spec.tag_corners_m()
    expected = floor_to_texture_px(corners_m, 1.0, p)
    found = tags.detect_tags(gray, expected_ids=ids)
    assert found.ids.tolist() == ids.tolist()
    np.testing.assert_allclose(found.corners_px, expected, atol=0.05)
    # at 400 px/m every tag edge falls on a pixel edge: unrefined corners are then exact
    img400, p400 = floor_texture(spec, 400.0)
    exact = tags.detect_tags(cv2.cvtColor(img400, cv2.COLOR_RGB2GRAY), refine_edges=False,
                             corner_refine="none")
    expected400 = floor_to_texture_px(corners_m, 1.0, p400)
    np.testing.assert_allclose(exact.corners_px, expected400, atol=1e-6)
    aruco = tags.detect_tags(cv2.cvtColor(img400, cv2.COLOR_RGB2GRAY), backend="aruco")
    assert aruco.ids.tolist() == ids.tolist()
    np.testing.assert_allclose(aruco.corners_px, expected400, atol=0.05)
    # the small tags at 302 px/m (4.5 px per bit), aruco's own corners are 0.8 px off; the
    # edge-line fit brings them to the truth too
    aruco302 = tags.detect_tags(gray, backend="aruco")
    np.testing.assert_allclose(aruco302.corners_px, expected[aruco302.ids], atol=0.05)
    # the pixel whose centre is at floor (0.05, 0.95) lies on no line or tag: paper colour
    u, v = np.rint(floor_to_texture_px([0.05, 0.95], 1.0, p)).astype(int)
    assert tuple(img[v, u]) == (247, 245, 240)


def test_floor_texture_rotated_tag_is_supersampled():
    from hitme.gridfile import GridSpec, GridTag

    c = np.array([0.5, 0.5])
    a = np.deg2rad(30)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    square = np.array([[-1, 1], [1, 1], [1, -1], [-1, -1]]) * 0.08
    corners = c + square @ rot.T
    spec = GridSpec("tag36h11", 1.0, 10, (GridTag(3, corners),))
    img, p = floor_texture(spec, 400)
    found = tags.detect_tags(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
    assert found.ids.tolist() == [3]
    np.testing.assert_allclose(found.corners_px[0], floor_to_texture_px(corners, 1.0, p),
                               atol=0.05)


def _cli(args, capsys):
    code = run(render, "grid", args)
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_writes_pdf_json_and_overview(tmp_path, capsys):
    out = tmp_path / "floor"
    code, stdout, err = _cli(["--size", "0.5", "--cells", "5", "--tag-size", "0.05",
                              "--tag-every", "2", "--page", "a4", "-o", str(out), "--json"],
                             capsys)
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["tags"] == 8 and summary["pages"] == summary["rows"] * summary["cols"]
    spec = load_grid(out / "grid.json")
    assert len(spec.tags) == 8 and spec.extra["tag_every"] == 2
    pdf = (out / "grid.pdf").read_bytes()
    boxes = re.findall(rb"/MediaBox \[\s*0 0 ([\d.]+) ([\d.]+)\s*\]", pdf)
    assert len(boxes) == summary["pages"]
    w_pt, h_pt = sorted(map(float, boxes[0]))
    assert (w_pt, h_pt) == pytest.approx((0.210 / INCH_M * 72, 0.297 / INCH_M * 72), abs=0.01)
    assert cv2.imread(str(out / "overview.png")) is not None
    # a second run refuses to overwrite, and says so in one line
    code, _, err = _cli(["--size", "0.5", "--cells", "5", "--tag-size", "0.05",
                         "--tag-every", "2", "-o", str(out)], capsys)
    assert code == 2 and "refusing to overwrite" in err and err.count("\n") == 1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--size", "4", "--cells", "40", "--tag-every", "1"], "larger than the tag cell"),
        (["--size", "4", "--cells", "10", "--tag-size", "0.3"], "smaller than one tag"),
        (["--size", "4", "--cells", "40", "--family", "tag99h9"], "--family"),
        (["--size", "4", "--cells", "40", "--page", "b5"], "not a4, a3, letter"),
        (["--size", "4", "--cells", "40", "--page", "roll:x"], "not a4, a3, letter"),
        (["--size", "0", "--cells", "40"], "--size"),
        (["--size", "4", "--cells", "40", "--tag-every", "1", "--tag-size", "0.01",
          "--family", "tag16h5"], "has only 30 ids"),
    ],
)
def test_cli_bad_arguments_exit_2_with_one_line(tmp_path, capsys, args, message):
    out = tmp_path / "o"
    code, stdout, err = _cli([*args, "-o", str(out)], capsys)
    assert code == 2
    assert message in err and err.count("\n") == 1 and stdout == ""
    assert not (out / "grid.json").exists() and not (out / "grid.pdf").exists()


def _unshifted(pages):
    """The same tiling started at the origin."""
    from grid.render import Page

    w, h = pages[0].window_m[2:]
    o = pages[0].overlap_m
    return tuple(
        Page(p.row, p.col, p.rows, p.cols, p.paper_w_m, p.paper_h_m,
             ((p.col - 1) * (w - o), (p.row - 1) * (h - o), w, h), p.origin_on_paper_m, o)
        for p in pages
    )


def test_tiling_is_shifted_to_keep_tags_off_the_cut_lines():
    from grid.render import split_tags

    spec = layout_grid(4.0, 40)
    # the paper's 4 m grid on A3: the same 165 pages, 25 tags on a cut line instead of 39
    pages = plan_pages(spec, parse_paper("a3"))
    assert len(pages) == 165
    assert len(split_tags(spec, pages)) == 25 < len(split_tags(spec, _unshifted(pages))) == 39
    # on a 0.914 m plotter roll with a 10 cm overlap: 5 strips and no tag on a cut line
    roll = plan_pages(spec, parse_paper("roll:0.914"), overlap_m=0.1)
    assert len(roll) == 5 and roll[0].rows == 1
    assert split_tags(spec, roll) == []
    # every part of the floor is on some page
    w = roll[0].window_m[2]
    assert min(p.window_m[0] for p in roll) <= 0
    assert max(p.window_m[0] + w for p in roll) >= 4.0
    # cut lines: the middle of each shared strip, none on the outer edges
    first, last = roll[0], roll[-1]
    assert first.cut_lines_m() == ([first.window_m[0] + w - 0.05], [])
    assert last.cut_lines_m() == ([last.window_m[0] + 0.05], [])


@pytest.mark.skipif(shutil.which("pdftoppm") is None, reason="poppler's pdftoppm not installed")
def test_the_pdf_itself_is_at_true_scale(tmp_path, capsys):
    """Rasterise grid.pdf with poppler (not matplotlib) and find the tags where they belong.

    At 254 dpi (0.1 mm pixels) every edge of this layout falls on a pixel edge; at other
    resolutions poppler's edge hinting snaps axis-aligned edges by up to half a pixel, which is
    the rasteriser's doing, not the PDF's."""
    out = tmp_path / "floor"
    code, _, err = _cli(["--size", "0.5", "--cells", "5", "--tag-size", "0.05", "--tag-every",
                         "2", "-o", str(out)], capsys)
    assert code == 0, err
    spec = load_grid(out / "grid.json")
    pages = plan_pages(spec, parse_paper("a4"))
    ids, corners_m = spec.tag_corners_m()
    dpi = 254
    subprocess.run(["pdftoppm", "-r", str(dpi), "-gray", "-png", "-f", "1", "-l", "2",
                    str(out / "grid.pdf"), str(tmp_path / "page")], check=True)
    rasters = sorted(tmp_path.glob("page-*.png"))
    assert len(rasters) == 2
    worst, found_ids = 0.0, []
    for page, raster in zip(pages[:2], rasters, strict=True):
        gray = cv2.imread(str(raster), cv2.IMREAD_GRAYSCALE)
        found = tags.detect_tags(gray, expected_ids=ids)
        found_ids += found.ids.tolist()
        for tag_id, corners in zip(found.ids, found.corners_px, strict=True):
            expected = floor_to_page_px(page, corners_m[ids == tag_id][0], dpi)
            worst = max(worst, float(np.linalg.norm(corners - expected, axis=1).max()))
    assert len(found_ids) >= 2
    assert worst < 0.1  # 0.01 mm


def test_a_roll_puts_every_seam_between_tag_columns(tmp_path, capsys):
    """The paper's 4 m grid on a 0.914 m roll: 9 of 80 tags split before, 0 now."""
    from grid.render import split_tags

    spec = layout_grid(4.0, 40)
    roll = plan_pages(spec, parse_paper("roll:0.914"))
    assert len(roll) == 5 and roll[0].rows == 1
    assert split_tags(spec, roll) == []
    ws = np.array([p.window_m[2] for p in roll])
    x0s = np.array([p.window_m[0] for p in roll])
    assert ws.max() <= 0.914 - 0.02 + 1e-12 and ws.min() >= SCALE_BAR_M  # within the roll
    assert x0s[0] <= 0 and x0s[-1] + ws[-1] >= 4.0  # the whole floor
    np.testing.assert_allclose(x0s[1:], x0s[:-1] + ws[:-1] - 0.01)  # neighbours share 1 cm
    cuts = sorted({x for p in roll for x in p.cut_lines_m()[0]})
    centres = spec.tag_corners_m()[1].mean(axis=1)[:, 0]
    gaps = np.abs(np.asarray(cuts)[:, None] - centres[None, :]).min(axis=1)
    assert gaps.min() > 0.06 + 0.001  # each cut clear of every tag's half side
    code, out, err = _cli(["--size", "4", "--cells", "40", "--page", "roll:0.914", "--json",
                           "-o", str(tmp_path / "floor")], capsys)
    assert code == 0, err
    assert json.loads(out)["split_tags"] == [] and "straddle" not in err


@pytest.mark.parametrize(("page", "advice"), [
    ("roll:0.15", "or use a roll wider than 0.15 m or a larger --overlap"),
    ("letter", "or use roll paper (e.g. --page roll:0.914) or a larger --overlap"),
])
def test_the_split_warning_never_suggests_the_paper_already_chosen(tmp_path, capsys, page,
                                                                    advice):
    code, _, err = _cli(["--size", "1", "--cells", "10", "--tag-size", "0.08", "--tag-every",
                         "2", "--page", page, "-o", str(tmp_path / "floor")], capsys)
    assert code == 0, err
    warning = [ln for ln in err.splitlines() if "straddle" in ln]
    assert len(warning) == 1 and warning[0].endswith(advice), err
