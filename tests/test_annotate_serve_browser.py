"""``annotate review --serve`` end to end: the real command, the system's Chromium driven by
Playwright, on the bundled sample.

The tests are the steps of one review, in order, sharing one browser and one server (a
module-scoped fixture: one Chromium start for the lot): load, step frames, fix the flagged
bounce (re-time and move by a click at a known pixel, checked against the geometry), reject,
add, undo/redo, a second tab, kill the server mid-review and resume, finish and compare the
written table with ``apply_decisions`` of the decisions file. Screenshots of the page go to
docs/ (so they stay current).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from annotate import review
from annotate.contact_motion import ball_centre_at, bounce_motion
from annotate.floorview import FloorView
from annotate.review_decisions import DecisionAction, apply_decisions, read_decisions
from annotate.review_state import log_path
from hitme.camerafile import load_camera
from hitme.video import read_frame_times

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"
DOCS = Path(__file__).resolve().parents[1] / "docs"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover - the test extra installs it
    sync_playwright = None

pytestmark = [
    pytest.mark.skipif(sync_playwright is None, reason="playwright is not installed "
                       "(pip install -e '.[test]')"),
    pytest.mark.skipif(CHROMIUM is None, reason="no Chromium on this machine (apt-get install "
                       "chromium; .ci/run does)"),
    pytest.mark.skipif(not (SAMPLE / "overhead.mp4").exists(), reason="no data/sample"),
]

RADIUS_M = 0.085
DISPLAY_PX = 600  # the page draws the 300 px view at 2x


def sample_table() -> pd.DataFrame:
    t = pd.read_csv(SAMPLE / "truth_bounces.csv")[
        ["throw", "bounce", "t_s", "x_m", "y_m", "sigma_t_s", "sigma_x_m", "sigma_y_m", "frame",
         "confidence", "source"]].copy()
    t = t.astype({c: float for c in ("sigma_t_s", "sigma_x_m", "sigma_y_m", "confidence")})
    t[["sigma_t_s", "sigma_x_m", "sigma_y_m"]] = [0.002, 0.003, 0.003]
    t.loc[4, "confidence"] = 0.5  # the one flagged bounce: first in the queue
    return t


class Run:
    """The command under test, started (and restarted) as a person starts it."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.bounces = tmp / "bounces.csv"
        self.out = tmp / "reviewed.csv"
        self.log = log_path(self.out)
        self.table = sample_table()
        self.table.to_csv(self.bounces, index=False)
        self.proc: subprocess.Popen | None = None
        self.url = ""
        self.first_lines: list[str] = []

    def start(self) -> None:
        args = [sys.executable, "-c", "from annotate.cli import main; main()", "review",
                str(self.bounces), "--video", str(SAMPLE / "overhead.mp4"), "--grid",
                str(SAMPLE / "grid.json"), "--camera", str(SAMPLE / "overhead_camera.yaml"),
                "-o", str(self.out), "--serve", "--port", "0"]
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.first_lines = []
        for line in self.proc.stdout:
            self.first_lines.append(line)
            if "review page" in line:
                self.url = line.split(": ", 1)[1].strip()
                return
        raise AssertionError(f"the server did not start: {self.proc.stderr.read()}")

    @property
    def base(self) -> str:
        return self.url.split("/?token=")[0]

    def decisions(self):
        return read_decisions(self.log) if self.log.exists() else []


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    r = Run(tmp_path_factory.mktemp("serve-browser"))
    r.start()
    yield r
    if r.proc is not None and r.proc.poll() is None:
        r.proc.kill()
        r.proc.wait()


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


@pytest.fixture(scope="module")
def page(browser, run):
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.errors = errors
    requests: list[str] = []
    pg.on("request", lambda r: requests.append(r.url))
    pg.requests = requests
    yield pg
    context.close()


def _open(pg, url: str) -> float:
    pg.goto(url)
    pg.wait_for_selector("body[data-ready='1']", timeout=20000)
    return float(pg.evaluate("window.hitmeReadyMs"))


def _frame_shown(pg) -> int:
    return int(pg.inner_text("#frameinfo").split()[1])


def _wait_for(pred, what: str, timeout_s: float = 10.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        out = pred()
        if out:
            return out
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_page_loads_with_the_flagged_bounce_first(run, page):
    ready_ms = _open(page, run.url)
    print(f"page ready {ready_ms:.0f} ms after navigation")
    # The token went into a cookie and out of the address bar.
    assert "token" not in page.url
    first = page.inner_text("#queue div.current")
    assert first.startswith("1. t2 b2") and "flagged" in first
    assert "bounce 2" in page.inner_text("#info") and "confidence 0.50" in page.inner_text("#info")
    keys = page.inner_text("#keys")
    for k in ("t", "r", "b", "Enter", "Ctrl+Z", "F"):
        assert k in keys
    assert not page.errors
    # Everything the page loads comes from this server (no CDN, nothing external).
    assert page.requests and all(u.startswith(run.base + "/") or u.startswith("data:")
                                 for u in page.requests), page.requests


def test_frame_stepping(run, page):
    times = read_frame_times(SAMPLE / "overhead.mp4")
    k = int(np.argmin(np.abs(times - run.table.t_s[4])))
    assert _frame_shown(page) == k
    page.keyboard.press("ArrowRight")
    assert _frame_shown(page) == k + 1
    assert page.get_attribute("#view", "src").endswith(f"/t2b2/{k + 1}")
    page.keyboard.press("Shift+ArrowRight")
    assert _frame_shown(page) == k + 6
    page.keyboard.press("ArrowLeft")
    assert _frame_shown(page) == k + 5
    page.keyboard.press("Home")
    assert _frame_shown(page) == k
    _wait_for(lambda: page.evaluate("document.getElementById('view').complete"), "the view")


def _expected_centre(table: pd.DataFrame, row: int, t_s: float) -> np.ndarray:
    """Where the automatic bounce puts the ball's centre at ``t_s``, seen on the plane
    z = D/2 through the sample's true camera (an oracle independent of the server's PnP)."""
    cam = load_camera(SAMPLE / "overhead_camera.yaml")
    c = ball_centre_at(bounce_motion(table, row, RADIUS_M), t_s)
    o = cam.centre_g()
    s = (RADIUS_M - o[2]) / (c[2] - o[2])
    return (o + s * (c - o))[:2]


def test_a_flagged_bounce_fixed_in_three_keys_and_one_click(run, page):
    times = read_frame_times(SAMPLE / "overhead.mp4")
    k = _frame_shown(page)
    row = run.table.iloc[4]
    # 1 key: the next frame; 2: it is the contact; 1 click: the ball's centre; 3: accept.
    x0, x1, y0, y1 = FloorView(row.x_m, row.y_m, 0.3, 0.002, RADIUS_M).extent
    seen = _expected_centre(run.table, 4, times[k + 1])
    # A known pixel: 7 mm east and 4 mm south of where the ball should be (1 px = 1 mm).
    px = round((seen[0] - x0) / (x1 - x0) * DISPLAY_PX) + 7.5
    py = round((y1 - seen[1]) / (y1 - y0) * DISPLAY_PX) + 4.5
    page.keyboard.press("ArrowRight")
    page.keyboard.press("t")
    box = page.locator("#view").bounding_box()
    page.mouse.click(box["x"] + px, box["y"] + py)
    page.keyboard.press("Enter")
    ds = _wait_for(lambda: [d for d in run.decisions() if d.x_m is not None and d.t_s is not None],
                   "the move in the decisions file")
    d = ds[0]
    assert (d.throw, d.bounce, d.action) == (2, 2, DecisionAction.MOVE)
    assert d.t_s == pytest.approx(times[k + 1], abs=1e-6)
    # The click, read in the view's metres (2 display px per view px of 2 mm) ...
    click = np.array([x0 + px / DISPLAY_PX * (x1 - x0), y1 - py / DISPLAY_PX * (y1 - y0)])
    # ... is the floor point moved by its offset from the expected centre at that frame.
    expected = np.array([row.x_m, row.y_m]) + click - seen
    assert np.hypot(d.x_m - expected[0], d.y_m - expected[1]) < 0.001
    assert np.hypot(d.x_m - row.x_m - 0.007, d.y_m - row.y_m + 0.004) < 0.0015
    _wait_for(lambda: page.inner_text("#queue div.current").startswith("2."), "the next bounce")


def test_reject_and_add_at_the_playhead(run, page):
    times = read_frame_times(SAMPLE / "overhead.mp4")
    second = page.inner_text("#queue div.current")
    page.keyboard.press("r")
    _wait_for(lambda: any(d.action is DecisionAction.REJECT for d in run.decisions()), "reject")
    rejected = [d for d in run.decisions() if d.action is DecisionAction.REJECT][0]
    assert second.startswith(f"2. t{rejected.throw} b{rejected.bounce}")
    page.keyboard.press("n")
    for _ in range(2):
        page.keyboard.press("Shift+ArrowRight")
    f = _frame_shown(page)
    page.keyboard.press("b")
    added = _wait_for(lambda: [d for d in run.decisions() if d.action is DecisionAction.ADD],
                      "the added bounce")[0]
    assert added.t_s == pytest.approx(times[f], abs=1e-6)
    assert 0 < added.x_m < 4 and 0 < added.y_m < 4
    _wait_for(lambda: "added bounce" in page.inner_text("#info"), "the added bounce shown")


def test_multi_level_undo_and_redo(run, page):
    def actions():
        return sorted(d.action.value for d in run.decisions())

    assert actions() == ["add", "move", "reject"]
    page.keyboard.press("u")
    _wait_for(lambda: actions() == ["move", "reject"], "undo of the add")
    page.keyboard.press("Control+z")
    _wait_for(lambda: actions() == ["move"], "undo of the reject")
    page.keyboard.press("Shift+U")
    _wait_for(lambda: actions() == ["move", "reject"], "redo of the reject")
    page.keyboard.press("Control+y")
    _wait_for(lambda: actions() == ["add", "move", "reject"], "redo of the add")


def test_a_second_tab_sees_the_first_ones_decisions(run, page):
    other = page.context.new_page()
    _open(other, run.base + "/")  # the cookie of the first load stands for the token
    assert "reject" in other.inner_text("#queue")
    r = [d for d in run.decisions() if d.action is DecisionAction.REJECT][0]
    page.click(f"#queue div[data-key='t{r.throw}b{r.bounce}']")
    page.keyboard.press("x")  # cleared in the first tab ...
    _wait_for(lambda: "reject" not in other.inner_text("#queue"), "the other tab to see it", 5)
    page.keyboard.press("r")  # ... and rejected again
    _wait_for(lambda: "reject" in other.inner_text("#queue"), "the other tab to see it", 5)
    other.close()


def test_killing_the_server_loses_nothing(run, page, tmp_path):
    before = run.log.read_text()
    assert len(run.decisions()) == 3
    run.proc.kill()  # SIGKILL: no chance to save anything on the way out
    run.proc.wait()
    run.start()
    assert any("resuming the review: 3 decision(s)" in line for line in run.first_lines)
    _open(page, run.url)
    assert run.log.read_text() == before
    queue = page.inner_text("#queue")
    assert "move" in queue and "reject" in queue and "added" in queue
    page.wait_for_selector("body[data-track='1']", timeout=30000)  # the timeline's track
    # The page as the docs show it; the checkout's copy is rewritten only when asked, so
    # a test run leaves the working tree as it found it.
    shot = DOCS / "review-serve.png" if os.environ.get("HITME_UPDATE_DOCS") else tmp_path / "p.png"
    page.screenshot(path=str(shot))
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_zoom_and_pan(run, page):
    page.keyboard.press("+")
    assert "scale(1.5)" in page.get_attribute("#zoomer", "style")
    box = page.locator("#stage").bounding_box()
    page.mouse.move(box["x"] + 300, box["y"] + 300)
    page.mouse.down()
    page.mouse.move(box["x"] + 340, box["y"] + 320, steps=4)
    page.mouse.up()
    style = page.get_attribute("#zoomer", "style")
    assert "translate(" in style and "translate(0px, 0px)" not in style
    n = len(run.decisions())
    page.keyboard.press("0")
    assert "scale(1)" in page.get_attribute("#zoomer", "style")
    assert len(run.decisions()) == n  # a drag pans: it is not a click on the ball


def test_dragging_the_bounce_on_the_timeline_re_times_it(run, page):
    times = read_frame_times(SAMPLE / "overhead.mp4")
    before = [d for d in run.decisions() if d.action is DecisionAction.MOVE][0]
    box = page.locator("#timeline").bounding_box()
    w = box["width"]

    def x_of(t):  # the page's timeline scale: 6 px margins, the video's first to last frame
        return box["x"] + 6 + (w - 12) * (t - times[0]) / (times[-1] - times[0])

    y = box["y"] + 5
    page.mouse.move(x_of(before.t_s), y)
    page.mouse.down()
    page.mouse.move(x_of(before.t_s) + 30, y, steps=5)
    page.mouse.up()
    target = times[int(np.argmin(np.abs(times - (before.t_s + 30 * (times[-1] - times[0])
                                                 / (w - 12)))))]
    after = _wait_for(lambda: [d for d in run.decisions() if d.action is DecisionAction.MOVE
                               and d.t_s != before.t_s], "the re-timed bounce")[0]
    assert after.t_s == pytest.approx(target, abs=(times[1] - times[0]) * 1.01)
    assert (after.x_m, after.y_m) == (before.x_m, before.y_m)  # the point stays


def test_finish_writes_the_reviewed_table_through_apply_decisions(run, page):
    page.once("dialog", lambda d: d.accept())
    page.keyboard.press("F")
    assert run.proc.wait(timeout=60) == 0, run.proc.stderr.read()
    out = run.proc.stdout.read()
    assert "1 rejected, 1 moved, 1 added" in out
    decisions = read_decisions(run.log)
    expected = apply_decisions(run.table, decisions,
                               frame_times_s=read_frame_times(SAMPLE / "overhead.mp4"),
                               click_sigma_m=0.005)
    written = pd.read_csv(run.out)
    pd.testing.assert_frame_equal(written, pd.read_csv(_as_csv(expected, run.tmp)))
    assert (written.source == "manual").sum() == 2
    rejected = pd.read_csv(review.rejections_path(run.out))
    assert len(rejected) == 1
    assert not page.errors


def _as_csv(table: pd.DataFrame, tmp: Path) -> Path:
    from hitme.fileio import write_csv_atomic

    p = tmp / "expected.csv"
    write_csv_atomic(p, table)
    return p
