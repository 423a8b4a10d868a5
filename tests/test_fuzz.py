"""Fuzz of the seven tools' inputs: every bad input is one line, exit 2, nothing written.

A table of hand-made bad inputs (damaged videos, CSVs, grid and camera files, options out of
their physical or memory bounds, existing outputs) run in-process through
:func:`tests.clitools.invoke`, and hypothesis where a family of inputs fits (arbitrary text
for seeds and numeric options, random bytes as a video, CSV, grid.json or camera file). Each
case asserts :func:`tests.clitools.assert_refused`: exit 2, one ``: error:`` line naming the
file or option, no traceback, no RuntimeWarning, no file created, changed or removed
(issue 16; the bounds are listed in docs/formats.md, "Bounds of the options").
"""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.clitools import assert_refused, invoke, snapshot

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "sample"

pytestmark = pytest.mark.skipif(not (SAMPLE / "overhead.mp4").exists(), reason="no data/sample")


def _png(path: Path, width: int, height: int) -> Path:
    import cv2

    ok, data = cv2.imencode(".png", np.full((height, width, 3), 90, np.uint8))
    assert ok
    path.write_bytes(data.tobytes())
    return path


@pytest.fixture(scope="module")
def bad(tmp_path_factory) -> Path:
    """A folder of hand-made bad inputs (read-only for the cases: they snapshot it)."""
    from hitme.video import write_video

    b = tmp_path_factory.mktemp("bad")
    _png(b / "odd.mp4", 641, 481)                     # a PNG renamed .mp4, odd size
    _png(b / "even.mp4", 640, 480)                    # a PNG renamed .mp4, even size
    (b / "empty.mp4").write_bytes(b"")
    (b / "noise.mp4").write_bytes(np.random.default_rng(0).bytes(4096))
    (b / "truncated.mp4").write_bytes((SAMPLE / "overhead.mp4").read_bytes()[:3000])
    write_video(b / "small.mp4", [np.full((240, 320, 3), 90, np.uint8)] * 3,
                [0.0, 1 / 30, 2 / 30])
    bounces = (SAMPLE / "truth_bounces.csv").read_text().splitlines()
    header = bounces[0].split(",")
    (b / "no_t.csv").write_text("\n".join(
        ",".join(c for i, c in enumerate(row.split(",")) if header[i] != "t_s")
        for row in bounces) + "\n")
    first = bounces[1].split(",")
    first[header.index("x_m")] = "abc"
    (b / "text_x.csv").write_text("\n".join([bounces[0], ",".join(first), *bounces[2:]]) + "\n")
    first[header.index("x_m")] = "nan"
    (b / "nan_x.csv").write_text("\n".join([bounces[0], ",".join(first), *bounces[2:]]) + "\n")
    (b / "run_no_t.csv").write_text("x_m,y_m,z_m\n0,1,2\n")
    (b / "run_mm.csv").write_text("t_s,x_m,y_m,z_m\n" + "".join(
        f"{0.5 + k / 30:.4f},{1000 + k},{2000 + k},{500 + k}\n" for k in range(30)))
    grid = json.loads((SAMPLE / "grid.json").read_text())
    (b / "notags.json").write_text(json.dumps({**grid, "tags": []}))
    (b / "grid_text.json").write_text("this is not json {")
    (b / "dec_nan.csv").write_text("throw,bounce,action,t_s,x_m,y_m\n1,1,move,,nan,0.9\n")
    (b / "seed.toml").write_text("seed = -1\n")
    (b / "grid_mm.toml").write_text("[grid]\nsize_m = 3000\n")
    (b / "exists.csv").write_text("keep me\n")
    (b / "exists_dir").mkdir()
    (b / "exists_dir" / "scene.json").write_text("{}\n")
    return b


def _expand(argv: list[str], bad: Path, out: Path) -> list[str]:
    return [a.format(S=SAMPLE, B=bad, O=out) for a in argv]


def refused(prog: str, argv: list[str], capsys, *names: str, folders: tuple[Path, ...]) -> None:
    """Run ``prog argv`` in-process and assert the project's refusal (and no RuntimeWarning)."""
    before = snapshot(*folders)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = invoke(prog, argv, capsys)
    runtime = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not runtime, f"RuntimeWarning(s): {runtime}\n{result.err}"
    assert_refused(result, *names, before=before, folders=folders)


OV = ["{S}/overhead.mp4", "--grid", "{S}/grid.json"]
CAM = ["--camera", "{S}/overhead_camera.yaml"]
WEB = ["{S}/webcam.mp4", "--camera", "{S}/webcam_camera.yaml"]
GRID4 = ["--size", "4", "--cells", "40", "--fps", "30"]

# (id, tool, argv, texts of the error line). {S}: data/sample, {B}: the bad inputs, {O}: an
# empty output folder. The first block is issue 16's items (each fails on the main of the
# issue), the second the cases the issue found solid (regressions).
CASES = [
    # item 4: sizes that cannot fit in memory, refused before allocating
    ("rate-memory", "estimate", ["truth", "{S}/truth_bounces.csv", "--rate", "1e9",
                                 "-o", "{O}/t.csv"], ["--rate", "GiB"]),
    ("throws-memory", "grid", ["validate", *GRID4, "--throws", "1000000000000"],
     ["--throws", "GiB"]),
    ("mc-draws-memory", "estimate", ["truth", "{S}/truth_bounces.csv", "--check-mc",
                                     "100000000", "-o", "{O}/t.csv"], ["--check-mc", "GiB"]),
    ("trajectories-memory", "avoid", ["compare", "--trajectories", "100000000000"],
     ["--trajectories", "GiB"]),
    # item 5: negative seeds
    ("simulate-seed", "simulate", ["experiment", "-o", "{O}/exp", "--seed", "-1"], ["--seed"]),
    ("simulate-campaign-seed", "simulate", ["campaign", "-o", "{O}/c", "--experiments", "1",
                                            "--seed", "-1"], ["--seed"]),
    ("simulate-config-seed", "simulate", ["experiment", "-o", "{O}/exp", "--config",
                                          "{B}/seed.toml"], ["seed.toml", "seed"]),
    ("estimate-mc-seed", "estimate", ["truth", "{S}/truth_bounces.csv", "--check-mc", "100",
                                      "--seed", "-1", "-o", "{O}/t.csv"], ["--seed"]),
    # item 6: a PNG renamed .mp4 (odd and even size), with and without --camera
    ("png-as-video", "annotate", ["bounces", "{B}/odd.mp4", "--grid", "{S}/grid.json",
                                  "-o", "{O}/b.csv"], ["odd.mp4", "still image"]),
    ("png-as-video-even", "annotate", ["bounces", "{B}/even.mp4", "--grid", "{S}/grid.json",
                                       *CAM, "-o", "{O}/b.csv"], ["even.mp4", "still image"]),
    ("png-as-video-track", "track", ["run", "{B}/odd.mp4", "--focal-px", "600",
                                     "-o", "{O}/r.csv"], ["odd.mp4", "still image"]),
    # item 9: physical options bounded by what the footage allows
    ("annotate-ball-100", "annotate", ["bounces", *OV, *CAM, "--ball-diameter", "100",
                                       "-o", "{O}/b.csv"], ["--ball-diameter", "millimetres"]),
    ("annotate-ball-1.7", "annotate", ["bounces", *OV, *CAM, "--ball-diameter", "1.7",
                                       "-o", "{O}/b.csv"], ["--ball-diameter", "at most 1 m"]),
    ("annotate-ball-footage", "annotate", ["bounces", *OV, "--ball-diameter", "0.5",
                                           "-o", "{O}/b.csv"], ["--ball-diameter", "px across"]),
    ("annotate-exposure", "annotate", ["bounces", *OV, *CAM, "--exposure", "10",
                                       "-o", "{O}/b.csv"], ["--exposure", "longer than a frame"]),
    ("track-ball-100", "track", ["run", *WEB, "--ball-diameter", "100", "-o", "{O}/r.csv"],
     ["--ball-diameter"]),
    ("track-focal-tiny", "track", ["run", *WEB, "--focal-px", "1e-9", "-o", "{O}/r.csv"],
     ["--focal-px", "field of view"]),
    ("track-focal-huge", "track", ["run", "{S}/webcam.mp4", "--focal-px", "1e6",
                                   "-o", "{O}/r.csv"], ["--focal-px", "field of view"]),
    ("estimate-ball-170", "estimate", ["truth", "{S}/truth_bounces.csv", "--ball-diameter",
                                       "170", "-o", "{O}/t.csv"], ["--ball-diameter"]),
    # item 10: sizes in millimetres taken as metres
    ("evaluate-size-mm", "grid", ["evaluate", "--size", "4000", "--cells", "40", "--fps",
                                  "30"], ["--size", "looks like millimetres"]),
    ("validate-size-mm", "grid", ["validate", "--size", "4000", "--cells", "40", "--fps", "30",
                                  "--throws", "100"], ["--size", "millimetres"]),
    ("design-height-mm", "grid", ["design", "--fps", "30", "--camera-resolution", "1920x1080",
                                  "--camera-height", "3500"], ["--camera-height", "millimetres"]),
    ("evaluate-error-mm", "grid", ["evaluate", *GRID4, "--position-error", "85"],
     ["--position-error"]),
    ("render-size-mm", "grid", ["render", "--size", "4000", "--cells", "40", "--tag-size",
                                "0.12", "-o", "{O}/floor"], ["--size", "millimetres"]),
    ("simulate-grid-mm", "simulate", ["experiment", "-o", "{O}/exp", "--config",
                                      "{B}/grid_mm.toml"], ["grid.size_m", "millimetres"]),
    ("estimate-cell-mm", "estimate", ["truth", "{S}/truth_bounces.csv", "--cell", "100",
                                      "-o", "{O}/t.csv"], ["--cell", "millimetres"]),
    ("estimate-centre-mm", "estimate", ["truth", "{S}/truth_bounces.csv", "--centre-height",
                                        "85", "-o", "{O}/t.csv"], ["--centre-height"]),
    ("report-ball-mm", "report", ["compare", "{B}/run_mm.csv", "--bounces",
                                  "{S}/truth_bounces.csv", "--ball-diameter", "170",
                                  "-o", "{O}/r.pdf"], ["--ball-diameter"]),
    # item 12 (track): a video of another size than its camera file, checked before tracking
    ("track-size", "track", ["run", "{B}/small.mp4", "--camera", "{S}/webcam_camera.yaml",
                             "-o", "{O}/r.csv"], ["webcam_camera.yaml", "320x240"]),
    ("track-size-allow-empty", "track", ["run", "{B}/small.mp4", "--camera",
                                         "{S}/webcam_camera.yaml", "--allow-empty",
                                         "-o", "{O}/r.csv"], ["webcam_camera.yaml", "320x240"]),
    # item 18
    ("baseline-above-trajectories", "avoid", ["compare", "--baseline-trajectories", "500",
                                              "--trajectories", "100"],
     ["--baseline-trajectories", "100"]),
    ("decision-nan", "annotate", ["review", "{S}/truth_bounces.csv", "--decisions",
                                  "{B}/dec_nan.csv", "-o", "{O}/rev.csv"],
     ["dec_nan.csv", "data row 1", "finite"]),
    ("grid-without-tags", "annotate", ["bounces", *OV[:1], "--grid", "{B}/notags.json",
                                       "-o", "{O}/b.csv"], ["grid.json"]),
    ("decide-position-1e300", "avoid", ["decide", "--position", "1e300", "0", "0",
                                        "--velocity", "0", "-5", "1"], ["--position"]),
    ("decide-velocity-1e300", "avoid", ["decide", "--position", "0", "2", "0.5",
                                        "--velocity", "0", "-5", "1e300"], ["--velocity"]),
    # --- already solid (regressions): damaged videos
    ("video-missing", "annotate", ["bounces", "{B}/none.mp4", "--grid", "{S}/grid.json",
                                   "-o", "{O}/b.csv"], ["none.mp4"]),
    ("video-empty", "annotate", ["bounces", "{B}/empty.mp4", "--grid", "{S}/grid.json",
                                 "-o", "{O}/b.csv"], ["empty.mp4"]),
    ("video-noise", "annotate", ["bounces", "{B}/noise.mp4", "--grid", "{S}/grid.json",
                                 "-o", "{O}/b.csv"], ["noise.mp4"]),
    ("video-truncated", "annotate", ["bounces", "{B}/truncated.mp4", "--grid",
                                     "{S}/grid.json", "-o", "{O}/b.csv"], ["truncated.mp4"]),
    ("video-noise-track", "track", ["run", "{B}/noise.mp4", "--focal-px", "600",
                                    "-o", "{O}/r.csv"], ["noise.mp4"]),
    ("grid-not-json", "annotate", ["bounces", *OV[:1], "--grid", "{B}/grid_text.json",
                                   "-o", "{O}/b.csv"], ["grid_text.json"]),
    # bounces.csv and run.csv
    ("bounces-no-t", "estimate", ["truth", "{B}/no_t.csv", "-o", "{O}/t.csv"],
     ["no_t.csv", "t_s"]),
    ("bounces-text", "estimate", ["truth", "{B}/text_x.csv", "-o", "{O}/t.csv"],
     ["text_x.csv", "x_m"]),
    ("bounces-nan", "estimate", ["truth", "{B}/nan_x.csv", "-o", "{O}/t.csv"],
     ["nan_x.csv", "x_m"]),
    ("run-no-t", "report", ["compare", "{B}/run_no_t.csv", "--bounces",
                            "{S}/truth_bounces.csv", "-o", "{O}/r.pdf"], ["run_no_t.csv"]),
    ("run-mm", "report", ["compare", "{B}/run_mm.csv", "--bounces", "{S}/truth_bounces.csv",
                          "-o", "{O}/r.pdf"], ["run_mm.csv"]),
    ("render-tag-mm", "grid", ["render", "--size", "4", "--cells", "4", "--tag-every", "1",
                               "--tag-size", "120", "-o", "{O}/floor"], ["--tag-size"]),
    # exists, no --force
    ("exists-estimate", "estimate", ["truth", "{S}/truth_bounces.csv", "-o", "{B}/exists.csv"],
     ["exists.csv"]),
    ("exists-annotate", "annotate", ["bounces", *OV, "-o", "{B}/exists.csv"], ["exists.csv"]),
    ("exists-track", "track", ["run", *WEB, "-o", "{B}/exists.csv"], ["exists.csv"]),
    ("exists-simulate", "simulate", ["experiment", "-o", "{B}/exists_dir"], ["exists_dir"]),
    ("exists-plot", "avoid", ["compare", "--trajectories", "10", "--plot",
                              "{B}/exists.csv"], ["exists.csv"]),
]


@pytest.mark.parametrize("prog, argv, names", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_refused(prog, argv, names, bad, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    refused(prog, _expand(argv, bad, out), capsys, *names, folders=(out, bad, SAMPLE))


def test_cases_have_unique_ids_and_cover_every_tool():
    assert len({c[0] for c in CASES}) == len(CASES)
    assert {c[1] for c in CASES} >= {"grid", "annotate", "estimate", "report", "track",
                                     "avoid", "simulate"}


def test_track_allow_empty_still_writes_an_empty_run_of_the_right_size(bad, tmp_path, capsys):
    """--allow-empty keeps its meaning for footage that fits the camera: a run.csv without rows."""
    import dataclasses

    from hitme.camerafile import load_camera, save_camera

    cam = load_camera(SAMPLE / "webcam_camera.yaml")
    save_camera(tmp_path / "small.yaml", dataclasses.replace(cam, width=320, height=240))
    res = invoke("track", ["run", bad / "small.mp4", "--camera", tmp_path / "small.yaml",
                           "--allow-empty", "-o", tmp_path / "r.csv"], capsys)
    assert res.code == 0, res.err
    assert (tmp_path / "r.csv").read_text().count("\n") == 1


# --- hypothesis: families of inputs ------------------------------------------------------

FEW = settings(max_examples=12, deadline=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture])


def _is_seed(text: str) -> bool:
    try:
        return int(text) >= 0
    except ValueError:
        return False


@FEW
@given(text=st.one_of(st.integers(-10**30, -1).map(str), st.text(max_size=8),
                      st.floats(allow_nan=True).map(repr)))
def test_any_bad_seed_is_refused_by_every_tool(text, bad, tmp_path, capsys):
    if _is_seed(text) or text.startswith("-") and not text.lstrip("-").strip():
        return
    if text.startswith("-") and not text[1:2].isdigit():
        return  # click reads "-x" as an option: a usage error of its own, tested below
    for prog, argv in [
        ("simulate", ["experiment", "-o", f"{bad}/exists_dir", "--seed", text]),
        ("estimate", ["truth", f"{SAMPLE}/truth_bounces.csv", "--check-mc", "10", "--seed",
                      text, "-o", f"{bad}/exists.csv"]),
        ("avoid", ["compare", "--trajectories", "1", "--seed", text]),
        ("grid", ["validate", *GRID4, "--throws", "10", "--seed", text]),
    ]:
        refused(prog, argv, capsys, "--seed", folders=(bad,))


@FEW
@given(text=st.one_of(st.text(max_size=10), st.floats(allow_nan=True, allow_infinity=True)
                      .map(repr), st.floats(min_value=1e4, max_value=1e300).map(repr)))
def test_any_bad_grid_size_is_refused(text, capsys):
    try:
        ok = 0 < float(text) <= 50
    except ValueError:
        ok = False
    if ok or text.startswith("-") and not text[1:2].isdigit():
        return
    refused("grid", ["evaluate", "--size", text, "--cells", "40", "--fps", "30"], capsys,
            "--size", folders=())


@FEW
@given(data=st.binary(max_size=2048))
def test_random_bytes_as_any_input_file(data, bad, tmp_path_factory, capsys):
    folder = tmp_path_factory.mktemp("bytes")
    for name in ("v.mp4", "b.csv", "g.json", "c.yaml"):
        (folder / name).write_bytes(data)
    out = folder / "out"
    out.mkdir()
    cases = [
        ("annotate", ["bounces", folder / "v.mp4", "--grid", SAMPLE / "grid.json",
                      "-o", out / "b.csv"], "v.mp4"),
        ("estimate", ["truth", folder / "b.csv", "-o", out / "t.csv"], "b.csv"),
        ("annotate", ["bounces", SAMPLE / "overhead.mp4", "--grid", folder / "g.json",
                      "-o", out / "b.csv"], "g.json"),
        ("report", ["compare", folder / "b.csv", "--bounces", SAMPLE / "truth_bounces.csv",
                    "-o", out / "r.pdf"], "b.csv"),
    ]
    for prog, argv, name in cases:
        refused(prog, [str(a) for a in argv], capsys, name, folders=(folder,))


def test_sample_untouched_by_the_suite():
    """The bundled sample is an input of every case above: still the committed bytes."""
    import subprocess

    if shutil.which("git") is None:
        pytest.skip("no git")
    res = subprocess.run(["git", "status", "--porcelain", "--", str(SAMPLE)], cwd=REPO,
                         capture_output=True, text=True)
    assert res.returncode != 0 or res.stdout == ""


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_the_bounds_refuse_what_is_not_a_number(value):
    """The library checks hold for values that never went through click's types (files,
    library calls): NaN and inf are no size and no exposure."""
    from hitme.errors import InputError
    from hitme.limits import GRID_SIDE, check_exposure, check_metres

    with pytest.raises(InputError, match="--size: .* is not a finite number"):
        check_metres(value, "--size", GRID_SIDE)
    with pytest.raises(InputError, match="--exposure: .* is not a finite number"):
        check_exposure(value, 1 / 30)
