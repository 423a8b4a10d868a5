"""Throughput of ``track run`` against pure decoding of the same file, side by side.

    python benchmarks/bench_track.py [VIDEO --camera CAMERA.yaml] [--repeats 3] [--cpu 0]

Both are measured in this one process, pinned to one core (``sched_setaffinity``) with OpenCV
single-threaded, alternating decode and track runs and keeping the best of each (these
machines are shared and noisy; the ratio is the figure to quote). Without a video, a 640x480
synthetic one (a yellow ball on a textured background, 150 frames) is written to a temporary
folder. The issue's target is at least 100 frames per second at 640x480 on one core.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
from timing import best_of

from hitme.camerafile import load_camera
from hitme.video import PixelFormat, decode_only
from track.cli import DEFAULT_HISTOGRAM
from track.histogram import load_histogram
from track.pipeline import FilterKind, TrackerConfig, track_video
from track.synthetic import ball_video
from track.video import read_frames


def synthetic_video(folder: Path, frames: int = 150) -> Path:
    t = np.arange(frames) / 30.0
    phase = (t % 1.0)
    p = np.column_stack([0.6 * np.sin(t), 3.0 - 1.5 * phase, 0.8 * phase - 1.2 * phase**2])
    path = folder / "bench.mp4"
    ball_video(path, p, t, focal_px=560.0)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("video", nargs="?", type=Path)
    ap.add_argument("--camera", type=Path)
    ap.add_argument("--histogram", type=Path, default=DEFAULT_HISTOGRAM)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cpu", type=int, default=None, help="Core to pin to (default: the first "
                    "allowed one).")
    a = ap.parse_args(argv)
    allowed = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {a.cpu if a.cpu is not None else allowed[0]})
    cv2.setNumThreads(1)
    hist = load_histogram(a.histogram)
    with tempfile.TemporaryDirectory() as tmp:
        video = a.video or synthetic_video(Path(tmp))
        camera = load_camera(a.camera) if a.camera else None
        focal = None if camera else (560.0, 560.0)
        n = decode_only(video, PixelFormat.BGR24)
        configs = {"paper": TrackerConfig(focal_px=focal),
                   "gravity": TrackerConfig(focal_px=focal, filter=FilterKind.GRAVITY),
                   "gravity + RTS": TrackerConfig(focal_px=focal, filter=FilterKind.GRAVITY,
                                                  smooth=True)}
        t_decode = []
        t_track = {k: [] for k in configs}
        for _ in range(a.repeats):
            t_decode.append(best_of(lambda: decode_only(video, PixelFormat.BGR24), 1)[0])
            for name, cfg in configs.items():
                t_track[name].append(best_of(
                    lambda cfg=cfg: track_video(video, hist, cfg, camera, allow_empty=True), 1)[0])
        h, w = next(iter(read_frames(video))).image_bgr.shape[:2]
    decode_fps = n / min(t_decode)
    print(f"video: {a.video or 'synthetic'} ({n} frames, {w}x{h}), one core "
          f"(cpu {sorted(os.sched_getaffinity(0))[0]}), best of {a.repeats}")
    print(f"{'pure decode (PyAV, BGR arrays)':34s} {decode_fps:8.1f} fps")
    ok = True
    for name, ts in t_track.items():
        fps = n / min(ts)
        ok &= fps >= 100
        print(f"{'track run, ' + name:34s} {fps:8.1f} fps   {fps / decode_fps:5.3f} x decode")
    print(f"target >= 100 fps at 640x480 on one core: {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
