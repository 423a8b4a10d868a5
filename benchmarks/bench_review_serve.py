"""How fast the review page answers: ``annotate review --serve`` on a 1080p video.

Measured side by side in one run and quoted as ratios to decoding one frame of the same file
(PyAV to numpy, sequentially: the whole file's decode time over its frames), never as an
absolute time in a test:

- the floor: that one frame's decode, the whole file's pure decode, and a cold seek (the
  on-demand decoder reaching the middle frame from its keyframe: what a frame the store
  cannot answer costs);
- how to store a frame's floor losslessly (:mod:`annotate.review_frames`), each way on the
  same 80 decoded frames around the clip's second keyframe: a raw copy (what keeping raw
  planes in memory costs), zlib levels 1, 2 and 6 on the planes, cv2 PNG (levels 0 and 1,
  the planes as images), and the one used: key frames deflated at level 1, the others as
  the blocks that differ from the last key frame (:class:`annotate.review_frames.FramePacker`);
- the start-up: the one decode of the video (:func:`annotate.review_scan.scan_video`:
  panels, frame clock, every frame stored, the track) as a multiple of the pure decode, and
  the bytes stored per frame (what a 20-minute 1080p30 session would hold, extrapolated);
- then, through a real HTTP client: (a) each bounce's view at the frames within 30 of it,
  (b) the FIRST view of frames far from every bounce (never asked before, for one bounce's
  view each), (c) random views at random frames;
- the page ready time (navigation to the first view shown) in Chromium via Playwright, on
  the bundled sample and on the 1080p video, median of ``--loads`` loads.

The store is capped at ``--memory-mb`` in memory (the rest spilled to its temporary folder),
small by default so that the run reads frames back from disk too.

The 1080p video is ``simulate experiment --preset hd --seed 1`` (made into ``--dir`` if it is
not there, 1-2 min; the directory is only read otherwise).

Usage::

    nice .venv/bin/python benchmarks/bench_review_serve.py [--dir /tmp/hitme-bench-annotate/hd1]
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


def decode_floor(video: Path) -> tuple[float, float, float]:
    """(one frame decoded sequentially, s; the whole file, s; a cold seek to the middle
    frame by the on-demand decoder, s)."""
    from annotate.review_seek import SeekingDecoder, keyframe_indices
    from hitme.video import decode_only, read_frame_times

    t0 = time.perf_counter()
    n = decode_only(video)
    whole = time.perf_counter() - t0
    times = read_frame_times(video)
    t0 = time.perf_counter()
    dec = SeekingDecoder(video, times, keyframe_indices(video, times))
    dec.frame_at(len(times) // 2, lambda f: None)
    dec.close()
    return whole / n, whole, time.perf_counter() - t0


def pack_alternatives(video: Path, crop, first: int = 200, count: int = 80
                      ) -> list[tuple[str, float, float]]:
    """Each way of storing a frame's floor on frames ``first..first+count``: (name, s per
    frame, bytes per frame)."""
    import zlib

    import cv2

    from annotate.review_frames import FramePacker
    from hitme.video import PixelFormat, read_frames

    frames = list(read_frames(video, PixelFormat.YUV420P, start=first, stop=first + count))

    def planes(f):
        raw = crop.raw(f)
        w, h = crop.x1 - crop.x0, crop.y1 - crop.y0
        q = (w // 2) * (h // 2)
        return (raw[:w * h].reshape(h, w), raw[w * h:w * h + q].reshape(h // 2, w // 2),
                raw[w * h + q:].reshape(h // 2, w // 2))

    def png(level):
        return lambda f: sum(len(cv2.imencode(".png", p, [cv2.IMWRITE_PNG_COMPRESSION, level])[1])
                             for p in planes(f))

    packer = FramePacker(crop)
    ways = [("raw copy (kept in memory)", lambda f: crop.raw(f).size)]
    ways += [(f"zlib level {lv}", lambda f, lv=lv: len(zlib.compress(crop.raw(f), lv)))
             for lv in (1, 2, 6)]
    ways += [(f"cv2 PNG level {lv}", png(lv)) for lv in (0, 1)]
    ways += [("blocks changed since the key frame (used)", lambda f: len(packer.pack(f)))]
    out = []
    for name, way in ways:
        t0 = time.perf_counter()
        sizes = [way(f) for f in frames]
        out.append((name, (time.perf_counter() - t0) / len(frames), float(np.mean(sizes))))
    return out


def start_review(folder: Path, bounces: Path, tmp: Path, memory_mb: float = 512):
    """A server in this process, as ``run_review`` builds it; (server, start-up s, the one
    decode's s)."""
    from annotate import review
    from annotate.review_frames import FrameStore
    from annotate.review_scan import scan_video
    from annotate.review_server import ReviewServer, ServeOptions
    from annotate.review_session import BrowserReview
    from annotate.review_state import ReviewLog
    from hitme.camerafile import load_camera
    from hitme.gridfile import load_grid

    t0 = time.perf_counter()
    table = pd.read_csv(bounces)
    spec = load_grid(folder / "grid.json")
    camera = folder / "overhead_camera.yaml"
    store = FrameStore(memory_bytes=int(memory_mb * 2**20), folder=tmp)
    scan = scan_video(folder / "overhead.mp4", table, review.review_order(table), spec,
                      load_camera(camera), store=store)
    log = ReviewLog(tmp / f"{folder.name}.decisions.csv")
    br = BrowserReview(scan, table, spec, folder / "overhead.mp4", log, 0.085, 0.005)
    server = ReviewServer(br, ServeOptions(port=0))
    startup = time.perf_counter() - t0
    server.start()
    return server, startup, scan.seconds


def timed_get(conn: http.client.HTTPConnection, server, path: str) -> float:
    t0 = time.perf_counter()
    conn.request("GET", path, headers={"X-Review-Token": server.options.token,
                                       "Host": f"127.0.0.1:{server.port}"})
    r = conn.getresponse()
    r.read()
    if r.status != 200:
        raise RuntimeError(f"{path}: {r.status}")
    return time.perf_counter() - t0


SEEDED = 2
"""Frames on each side of a bounce whose views the decode rendered (the panels')."""


def far_views(br, rng: np.random.Generator) -> list[tuple[str, int]]:
    """Every (bounce, frame) whose view was not rendered during the decode, shuffled."""
    pairs = [(key, k) for key, p in br.panels.items() for k in range(len(br.times))
             if abs(k - br.nearest_index(p.t_s)) > SEEDED]
    return [pairs[i] for i in rng.permutation(len(pairs))]


def served_views(server, far: list[tuple[str, int]], rng: np.random.Generator
               ) -> dict[str, np.ndarray]:
    br = server.review
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=60)
    n = len(br.times)
    keys = list(br.panels)
    around = [timed_get(conn, server, f"/api/view/{key}/{k}")
              for key, p in br.panels.items()
              for k in range(max(br.nearest_index(p.t_s) - 30, 0),
                             min(br.nearest_index(p.t_s) + 31, n))]
    first = [timed_get(conn, server, f"/api/view/{key}/{k}") for key, k in far]
    rand = [timed_get(conn, server, f"/api/view/{keys[int(rng.integers(len(keys)))]}/"
                      f"{int(rng.integers(n))}") for _ in range(40)]
    conn.close()
    return {"around": np.array(around), "far_first": np.array(first), "random": np.array(rand)}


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


def report(name: str, s: np.ndarray, floor_s: float) -> None:
    q = [np.median(s), np.percentile(s, 95), s.max()]
    print(f"  {name:<46} {len(s):4d}  " + "  ".join(
        f"{1e3 * v:7.1f} ms {v / floor_s:6.1f}x" for v in q))


def scan_line(br, whole_s: float, scan_s: float, startup_s: float) -> None:
    st = br.frames.store
    n = len(br.times)
    per_frame = (st.in_memory + st.on_disk) / max(len(st), 1)
    c = br.frames.crop
    print(f"  start-up {startup_s:6.2f} s, of which the one decode (panels, clock, every "
          f"frame stored, track) {scan_s:6.2f} s = {scan_s / whole_s:4.2f}x the pure decode "
          f"of the file ({n} frames, {len(st)} stored)")
    print(f"  stored: crop {c.x1 - c.x0}x{c.y1 - c.y0} of {c.width}x{c.height}, "
          f"{per_frame / 1e3:.0f} kB/frame; {st.in_memory / 2**20:.0f} MB in memory "
          f"(cap {st.memory_bytes / 2**20:.0f} MB), {st.on_disk / 2**20:.0f} MB on disk; "
          f"20 min of 1080p30 would be {36000 * per_frame / 2**30:.1f} GB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", type=Path, default=Path("/tmp/hitme-bench-annotate/hd1"))
    ap.add_argument("--loads", type=int, default=5)
    ap.add_argument("--memory-mb", type=float, default=64)
    args = ap.parse_args()
    folder = ensure_video(args.dir)
    tmp = Path(tempfile.mkdtemp(prefix="bench-review-serve-"))
    try:
        run(args, folder, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run(args, folder: Path, tmp: Path) -> None:
    video = folder / "overhead.mp4"
    per_frame, whole, seek = decode_floor(video)
    print(f"1080p video {video}")
    print(f"  decode one frame (sequential)  {1e3 * per_frame:7.1f} ms   the whole file "
          f"{whole:6.2f} s   cold seek to the middle frame {1e3 * seek:6.1f} ms "
          f"({seek / per_frame:.0f}x)")
    server, startup, scan_s = start_review(folder, bounces_of(folder, tmp), tmp,
                                           args.memory_mb)
    rng = np.random.default_rng(1)
    br = server.review
    try:
        late = served_views(server, far_views(br, rng)[:60], rng)
        scan_line(br, whole, scan_s, startup)
        print(f"  {'views served':<46} {'n':>4}  {'median':>17}  {'p95':>17}  {'max':>17}"
              "   (x: one frame's decode)")
        report("near a bounce (within 30 frames)", late["around"], per_frame)
        report("far frames, first view", late["far_first"], per_frame)
        report("random frames, random bounces", late["random"], per_frame)
        print("  frames decoded again on demand: "
              + ("none" if br.frames._decoder is None else f"{br.frames._decoder.decoded}"))
        hd_ready = page_ready_ms(server.url, args.loads)
        print("  storing one frame's floor losslessly, per frame (x: one frame's decode):")
        for name, t, size in pack_alternatives(video, br.frames.crop):
            print(f"    {name:<44} {1e3 * t:7.1f} ms {t / per_frame:5.2f}x  "
                  f"{size / 1e3:6.0f} kB")
    finally:
        server.stop()
    server, _, _ = start_review(SAMPLE, bounces_of(SAMPLE, tmp), tmp)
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
