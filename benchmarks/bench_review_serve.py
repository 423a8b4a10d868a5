"""How fast the review page answers: ``annotate review --serve`` on a 1080p video.

Measured side by side in one run (never an absolute time in a test):

- the floor: decoding one frame of the same file (PyAV to numpy, sequentially: the whole
  file's decode time over its frames), and a cold seek (open, seek to the keyframe before a
  frame, decode to it);
- the page's view requests through a real HTTP client, once the background scan has
  rendered the views around every bounce: (a) each bounce's view at the frames within 30 of
  it (what a person reviews), (b) stepping one bounce's view forward frame by frame from a
  frame the scan did not render for it (its first step: a seek; then the open decoder
  decodes on), (c) stepping back over the same frames (the frame cache), (d) random views
  at random frames (cold seeks where not rendered ahead);
- the start: reading the inputs and the first decode until the URL is printed, and the
  scan;
- the page ready time (navigation to the first view shown) in Chromium via Playwright, on
  the bundled sample and on the 1080p video, median of ``--loads`` loads.

The 1080p video is ``simulate experiment --preset hd --seed 1`` (made into ``--dir`` if it is
not there, 1-2 min; the directory is only read otherwise).

Usage::

    .venv/bin/python benchmarks/bench_review_serve.py [--dir /tmp/hitme-bench-annotate/hd1]
"""

from __future__ import annotations

import argparse
import http.client
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "data" / "sample"
COLUMNS = ["throw", "bounce", "t_s", "x_m", "y_m", "sigma_t_s", "sigma_x_m", "sigma_y_m", "frame",
           "confidence", "source"]


def ensure_video(folder: Path) -> Path:
    if not (folder / "overhead.mp4").exists():
        subprocess.run([sys.executable, "-c", "from simulate.cli import main; main()",
                        "experiment", "--preset", "hd", "--seed", "1", "-o", str(folder)],
                       check=True)
    return folder


def bounces_of(folder: Path, tmp: Path) -> Path:
    """The true bounces as a bounces.csv with error bars, the second one flagged."""
    t = pd.read_csv(folder / "truth_bounces.csv")[COLUMNS].copy()
    t = t.astype({c: float for c in ("sigma_t_s", "sigma_x_m", "sigma_y_m", "confidence")})
    t[["sigma_t_s", "sigma_x_m", "sigma_y_m"]] = [0.002, 0.003, 0.003]
    t.loc[1, "confidence"] = 0.5
    out = tmp / f"{folder.name}-bounces.csv"
    t.to_csv(out, index=False)
    return out


def decode_floor(video: Path) -> tuple[float, float]:
    """(one frame decoded sequentially, s; one cold seek to the middle frame, s)."""
    from annotate.review_frames import FrameCache
    from hitme.video import decode_only, read_frame_times

    t0 = time.perf_counter()
    n = decode_only(video)
    per_frame = (time.perf_counter() - t0) / n
    times = read_frame_times(video)
    t0 = time.perf_counter()
    FrameCache(video, times).get(len(times) // 2)
    return per_frame, time.perf_counter() - t0


def start_review(folder: Path, bounces: Path, tmp: Path):
    """A server in this process, as ``run_review`` builds it; (server, start-up s)."""
    from annotate import review
    from annotate.panels import collect_panels
    from annotate.review_server import ReviewServer, ServeOptions
    from annotate.review_session import BrowserReview
    from annotate.review_state import ReviewLog
    from hitme.camerafile import load_camera
    from hitme.gridfile import load_grid
    from hitme.video import read_frame_times

    t0 = time.perf_counter()
    table = pd.read_csv(bounces)
    spec = load_grid(folder / "grid.json")
    camera = folder / "overhead_camera.yaml"
    data = collect_panels(folder / "overhead.mp4", table, review.review_order(table), spec,
                          load_camera(camera))
    times = read_frame_times(folder / "overhead.mp4")
    log = ReviewLog(tmp / f"{folder.name}.decisions.csv")
    br = BrowserReview(data, table, spec, folder / "overhead.mp4", times, log, 0.085, 0.005)
    server = ReviewServer(br, ServeOptions(port=0))
    startup = time.perf_counter() - t0
    server.start()
    return server, startup


def timed_get(conn: http.client.HTTPConnection, server, path: str) -> float:
    t0 = time.perf_counter()
    conn.request("GET", path, headers={"X-Review-Token": server.options.token,
                                       "Host": f"127.0.0.1:{server.port}"})
    r = conn.getresponse()
    r.read()
    if r.status != 200:
        raise RuntimeError(f"{path}: {r.status}")
    return time.perf_counter() - t0


def _outside_prefetch(br, key: str, count: int) -> int:
    """The first of ``count`` frames in a row whose view of item ``key`` the scan did not
    render ahead (more than PREFETCH_FRAMES from that bounce)."""
    free = [br.views.get(key, k) is None for k in range(len(br.times))]
    for k in range(len(free) - count):
        if all(free[k:k + count]):
            return k
    raise RuntimeError(f"no {count} frames in a row outside the views rendered ahead")


def view_times(server) -> dict[str, np.ndarray]:
    br = server.review
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=60)
    t0 = time.perf_counter()
    while br.track is None:
        time.sleep(0.1)
    scan_s = time.perf_counter() - t0
    n = len(br.times)
    key0 = next(iter(br.panels))
    around = [timed_get(conn, server, f"/api/view/{key}/{k}")
              for key, p in br.panels.items()
              for k in range(max(br.nearest_index(p.t_s) - 30, 0),
                             min(br.nearest_index(p.t_s) + 31, n))]
    far = _outside_prefetch(br, key0, 30)
    forward = [timed_get(conn, server, f"/api/view/{key0}/{k}") for k in range(far, far + 30)]
    back = [timed_get(conn, server, f"/api/view/{key0}/{k}") for k in range(far + 29, far - 1, -1)]
    rng = np.random.default_rng(1)
    keys = list(br.panels)
    cold = [timed_get(conn, server, f"/api/view/{keys[int(rng.integers(len(keys)))]}/"
                      f"{int(rng.integers(n))}") for _ in range(8)]
    conn.close()
    return {"scan_s": np.array([scan_s]), "around": np.array(around),
            "forward": np.array(forward[1:]), "forward_first": np.array(forward[:1]),
            "back": np.array(back), "cold": np.array(cold)}


def page_ready_ms(url: str, loads: int) -> float | None:
    chromium = shutil.which("chromium")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return None
    if chromium is None:
        return None
    out = []
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
        for _ in range(loads):
            ctx = b.new_context(viewport={"width": 1400, "height": 900})
            page = ctx.new_page()
            page.goto(url)
            page.wait_for_selector("body[data-ready='1']", timeout=30000)
            out.append(float(page.evaluate("window.hitmeReadyMs")))
            ctx.close()
        b.close()
    return float(np.median(out))


def report(name: str, ms: np.ndarray, floor_ms: float) -> None:
    print(f"  {name:<44} median {np.median(ms):7.1f} ms  p95 {np.percentile(ms, 95):7.1f} ms  "
          f"max {ms.max():7.1f} ms  ({np.median(ms) / floor_ms:5.2f}x one frame's decode)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", type=Path, default=Path("/tmp/hitme-bench-annotate/hd1"))
    ap.add_argument("--loads", type=int, default=5)
    args = ap.parse_args()
    folder = ensure_video(args.dir)
    tmp = Path(tempfile.mkdtemp(prefix="bench-review-serve-"))
    per_frame, seek = decode_floor(folder / "overhead.mp4")
    floor_ms = 1e3 * per_frame
    print(f"1080p video {folder / 'overhead.mp4'}")
    print(f"  decode one frame (sequential)               {floor_ms:7.1f} ms")
    print(f"  cold seek to the middle frame               {1e3 * seek:7.1f} ms")
    server, startup = start_review(folder, bounces_of(folder, tmp), tmp)
    try:
        times = view_times(server)
        print(f"  start-up until the URL is printed           {startup:7.2f} s")
        print(f"  background scan (track + views ahead)       {times['scan_s'][0]:7.2f} s")
        ms = {k: 1e3 * v for k, v in times.items() if k != "scan_s"}
        report("views within 30 frames of a bounce", ms["around"], floor_ms)
        report("first step outside them (a seek)", ms["forward_first"], floor_ms)
        report("stepping forward outside them", ms["forward"], floor_ms)
        report("stepping back over them", ms["back"], floor_ms)
        report("random frames anywhere (cold seeks)", ms["cold"], floor_ms)
        hd_ready = page_ready_ms(server.url, args.loads)
    finally:
        server.stop()
    server, _ = start_review(SAMPLE, bounces_of(SAMPLE, tmp), tmp)
    try:
        sample_ready = page_ready_ms(server.url, args.loads)
    finally:
        server.stop()
    for name, v in (("the sample", sample_ready), ("the 1080p video", hd_ready)):
        print(f"page ready on {name:<16} "
              + ("(no Chromium/Playwright)" if v is None else f"{v:7.0f} ms (median of "
                 f"{args.loads} loads, navigation to the first view shown)"))
    print("a flagged bounce fixed (re-timed one frame and moved): 3 keys (→, t, Enter) and "
          "1 click; moved only: 1 click and 1 key (Enter); rejected: r, Enter")


if __name__ == "__main__":
    main()
