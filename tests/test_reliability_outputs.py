"""Issue 16, the outputs: through the console scripts, nothing half-written, nothing of the
user's destroyed, every failing disk one line and exit 2 (docs/formats.md, "Outputs").

Real file systems where the machine allows it: a read-only and a 64 KiB tmpfs (mounting needs
root); otherwise an injected EACCES and an RLIMIT_FSIZE in the child (writes past it fail with
EFBIG). Inputs are copied first: on a broken build these commands destroy what they are given.
"""

from __future__ import annotations

import contextlib
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from tests.clitools import assert_refused, command, console, invoke, snapshot
from tests.conftest import SAMPLE

needs_sample = pytest.mark.skipif(not (SAMPLE / "overhead.mp4").exists(),
                                  reason="bundled sample missing")
#: annotate bounces on the sample, the quick way (known camera, no audio): ~2.5 s of CPU
FAST = ["--camera", "overhead_camera.yaml", "--audio", "off"]


@contextlib.contextmanager
def _tmpfs(options: str):
    """A tmpfs mounted with ``options``, or None when this machine does not allow it."""
    d = tempfile.mkdtemp(prefix="hitme-tmpfs-")
    ok = shutil.which("mount") and subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", d], capture_output=True).returncode == 0
    try:
        yield Path(d) if ok else None
    finally:
        if ok:
            subprocess.run(["umount", "-l", d], capture_output=True)
        os.rmdir(d)


def _limit_file_size(limit: int):
    def limit_in_child() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails: EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return limit_in_child


@pytest.fixture
def full_disk(tmp_path):
    """(folder, Popen keywords): a 64 KiB file system, or a 64 KiB file-size limit."""
    with _tmpfs("size=64k") as d:
        if d is not None:
            yield d, {}
        else:
            (tmp_path / "full").mkdir()
            yield tmp_path / "full", {"preexec_fn": _limit_file_size(64 * 1024)}


@pytest.fixture
def sample(tmp_path):
    """The bundled sample, copied (work folder ``w``)."""
    w = tmp_path / "w"
    shutil.copytree(SAMPLE, w)
    return w


def _left(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


# --- item 1: an output folder that cannot be written ----------------------------------------

@needs_sample
def test_unwritable_folder_is_one_line_in_every_tool(sample, capsys, monkeypatch):
    with _tmpfs("ro,size=64k") as ro:
        if ro is None:  # not root: an injected EACCES, as a folder without permission gives
            ro = sample / "locked"
            ro.mkdir()
            real = tempfile.mkstemp

            def mkstemp(*args, **kwargs):
                if Path(kwargs.get("dir", ".")).resolve().is_relative_to(ro.resolve()):
                    raise PermissionError(13, "Permission denied", str(kwargs["dir"]))
                return real(*args, **kwargs)
            monkeypatch.setattr(tempfile, "mkstemp", mkstemp)
        s = sample
        cases = [
            ("estimate", ["truth", s / "truth_bounces.csv", "-o", ro / "truth.csv"]),
            ("annotate", ["bounces", s / "overhead.mp4", "--grid", s / "grid.json",
                          "-o", ro / "b.csv"]),
            ("track", ["run", s / "webcam.mp4", "--camera", s / "webcam_camera.yaml",
                       "-o", ro / "run.csv"]),
            ("report", ["compare", s / "truth_trajectory.csv", "--bounces",
                        s / "truth_bounces.csv", "-o", ro / "r.pdf"]),
            ("grid", ["render", "--size", "1", "--cells", "10", "--tag-size", "0.08",
                      "--tag-every", "5", "-o", ro / "floor"]),
            ("grid", ["validate", "--size", "4", "--cells", "40", "--fps", "30",
                      "--throws", "100", "--plot", ro / "bound.png"]),
            ("avoid", ["compare", "--trajectories", "10", "--plot", ro / "fig3.png"]),
            ("simulate", ["experiment", "--preset", "small", "-o", ro / "exp"]),
        ]
        before = snapshot(s, ro)
        for prog, argv in cases:
            r = invoke(prog, argv, capsys)
            assert_refused(r, str(ro), "cannot write it", before=before, folders=(s, ro))


# --- item 2: a full disk, and stdout to a full device ----------------------------------------

@needs_sample
def test_full_disk_is_one_line_and_leaves_nothing(sample, full_disk):
    """estimate's truth.csv (100 KB) does not fit."""
    full, popen = full_disk
    r = console("estimate", ["truth", sample / "truth_bounces.csv", "-o", full / "truth.csv"],
                **popen)
    assert_refused(r, f"{full / 'truth.csv'}: cannot write it")
    assert _left(full) == []


def test_stdout_to_a_full_device_is_one_line_exit_2():
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    with open("/dev/full", "w") as full:
        r = console("avoid", ["compare", "--trajectories", "20", "--json"], stdout=full,
                    stderr=subprocess.PIPE)
    assert_refused(r, "stdout", "No space left on device")


# --- items 13, 14: all outputs or none; no folder left behind --------------------------------

@needs_sample
def test_a_later_output_failing_leaves_none_of_the_earlier_ones(sample, full_disk, tmp_path):
    """--debug's overlay.png (330 KB) does not fit: bounces.csv and the camera file, written
    before it on main, must not appear either, nor the --debug folder."""
    full, popen = full_disk
    out = tmp_path / "out"
    out.mkdir()
    r = console("annotate", ["bounces", "overhead.mp4", "--grid", "grid.json", *FAST,
                             "-o", out / "b.csv", "--save-camera", out / "cam.yaml",
                             "--debug", full / "dbg"], cwd=sample, **popen)
    assert_refused(r, str(full / "dbg"), "cannot write it")
    assert _left(out) == [] and _left(full) == []


# --- item 14: SIGINT at several points of a long run -----------------------------------------

def _interrupt_when(folder: Path, ready, argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    proc = subprocess.Popen(command("annotate", argv), cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not ready(folder):
            assert proc.poll() is None, f"ended before the point: {proc.communicate()}"
            assert time.monotonic() < deadline
            time.sleep(0.01)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


def _staged(folder: Path) -> bool:
    """The command is running: it has staged its bounces.csv (and so handles signals)."""
    return any(folder.glob(".b.csv.*.tmp"))


@needs_sample
@pytest.mark.parametrize("point", ["start", "video", "writing"])
def test_sigint_leaves_nothing_and_says_aborted_on_one_line(sample, tmp_path, point):
    out = tmp_path / "out"
    out.mkdir()
    started: list[float] = []

    def ready(folder: Path) -> bool:
        if point == "writing":  # the debug pictures are being staged: the last second
            return any(p.stat().st_size > 0 for p in (folder / "dbg").glob(".*.tmp"))
        if not _staged(folder):
            return False
        started.append(time.monotonic())
        return point == "start" or time.monotonic() - started[0] > 1.0

    argv = ["bounces", "overhead.mp4", "--grid", "grid.json", *FAST, "-o", out / "b.csv",
            "--save-camera", out / "cam.yaml", "--debug", out / "dbg"]
    for _ in range(3):
        done = _interrupt_when(out, ready, argv, sample)
        if done.returncode != 0:
            break
        # On a loaded machine the last second can end before the signal lands: the command
        # then finished and wrote everything (a run, not a half-written one); start again.
        assert (out / "b.csv").exists(), done.stderr
        shutil.rmtree(out)
        out.mkdir()
        started.clear()
    assert done.returncode == 130, done.stderr
    assert done.stderr.splitlines()[-1] == "annotate: aborted", done.stderr
    assert "\n\n" not in done.stderr and not done.stderr.startswith("\n"), repr(done.stderr)
    assert "Traceback" not in done.stderr
    assert _left(out) == []  # no bounces.csv, no camera file, no --debug folder, no temp file


# --- item 15: concurrent runs writing the same new -o ----------------------------------------

def _race(prog: str, argv: list[str], n: int, cwd: Path) -> list[subprocess.CompletedProcess]:
    procs = [subprocess.Popen(command(prog, argv), cwd=cwd, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(n)]
    outs = [p.communicate(timeout=120) for p in procs]
    return [subprocess.CompletedProcess(argv, p.returncode, *o)
            for p, o in zip(procs, outs, strict=True)]


def _one_winner(done, target: Path) -> None:
    codes = sorted(d.returncode for d in done)
    assert codes == [0] + [2] * (len(done) - 1), [(d.returncode, d.stderr) for d in done]
    for d in done:
        if d.returncode == 2:
            errors = [ln for ln in d.stderr.splitlines() if ": error:" in ln]
            assert len(errors) == 1 and str(target.name) in errors[0] and "exists" in errors[0]
    assert sorted(p.name for p in target.parent.iterdir()) == [target.name]  # no temp left


@needs_sample
@pytest.mark.parametrize("n", [2, 4])
def test_concurrent_estimates_one_wins_the_others_get_exists(sample, tmp_path, n, capsys):
    out = tmp_path / "out"
    out.mkdir()
    argv = ["truth", sample / "truth_bounces.csv", "--rate", "1000", "-o", out / "truth.csv"]
    done = _race("estimate", argv, n, sample)
    _one_winner(done, out / "truth.csv")
    alone = tmp_path / "alone.csv"
    assert invoke("estimate", [*argv[:-1], alone], capsys).code == 0
    assert (out / "truth.csv").read_bytes() == alone.read_bytes()  # the winner's, complete


@needs_sample
def test_two_concurrent_annotations_one_wins(sample, tmp_path):
    from hitme.tables import load_bounces

    out = tmp_path / "out"
    out.mkdir()
    done = _race("annotate", ["bounces", "overhead.mp4", "--grid", "grid.json", *FAST,
                              "-o", out / "b.csv"], 2, sample)
    _one_winner(done, out / "b.csv")
    winner = next(d for d in done if d.returncode == 0)
    assert winner.stdout.startswith("9 bounce(s) in 3 throw(s) -> ")
    assert len(load_bounces(out / "b.csv", complete=True)) == 9


# --- item 16: an output that is an input, or another output ----------------------------------

@needs_sample
def test_outputs_that_are_inputs_or_each_other_are_refused_even_with_force(sample, capsys):
    s = sample
    os.link(s / "truth_bounces.csv", s / "hard.csv")
    (s / "sym.csv").symlink_to(s / "truth_bounces.csv")
    (s / "run.csv").write_text("t_s,x_m,y_m,z_m\n0.6,0,2,1\n0.7,0,2,1\n")
    cases = [
        ("annotate", ["bounces", s / "overhead.mp4", "--grid", s / "grid.json",
                      "-o", s / "overhead.mp4", "--force"], "VIDEO"),
        ("annotate", ["bounces", s / "overhead.mp4", "--grid", s / "grid.json",
                      "-o", s / "grid.json", "--force"], "--grid"),
        ("annotate", ["bounces", s / "overhead.mp4", "--grid", s / "grid.json",
                      "-o", s / "dbg" / "observations.csv", "--debug", s / "dbg"], "--debug"),
        ("track", ["run", s / "webcam.mp4", "-o", s / "webcam.mp4", "--force"], "VIDEO"),
        ("track", ["run", s / "webcam.mp4", "-o", s / "x.csv", "--detections", s / "x.csv",
                   "--force"], "-o"),
        ("estimate", ["truth", s / "truth_bounces.csv", "-o", s / "truth_bounces.csv",
                      "--force"], "BOUNCES"),
        ("estimate", ["truth", s / "truth_bounces.csv", "-o", s / "hard.csv", "--force"],
         "BOUNCES"),
        ("estimate", ["truth", s / "truth_bounces.csv", "-o", s / "sym.csv", "--force"],
         "BOUNCES"),
        ("estimate", ["truth", s / "truth_bounces.csv", "--at", s / "run.csv",
                      "-o", s / "run.csv", "--force"], "--at"),
    ]
    before = snapshot(s)
    for prog, argv, other in cases:
        r = invoke(prog, argv, capsys)
        assert_refused(r, f"is also {other}", "must differ", before=before, folders=(s,))


# --- item 17: --merge gives a person's rows back byte for byte -------------------------------

@needs_sample
def test_merge_keeps_manual_rows_byte_identical_and_crlf(sample, tmp_path, annotated_sample):
    out = tmp_path / "b.csv"
    base = ["bounces", "overhead.mp4", "--grid", "grid.json", *FAST, "-o", out]
    lines = annotated_sample.bounces.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[2].split(",")  # throw 1, bounce 2: corrected by a person
    cells[header.index("x_m")] = "0.3412345678912"
    cells[header.index("source")] = "manual"
    lines[2] = ",".join(cells)
    out.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    manual = lines[2].encode() + b"\r\n"
    r = console("annotate", [*base, "--merge"], cwd=sample)
    assert r.code == 0, r.err
    merged = out.read_bytes()
    assert manual in merged.splitlines(keepends=True)  # byte for byte, CRLF kept
    assert merged.count(b"\r\n") == merged.count(b"\n") == len(lines)


# --- item 18 -----------------------------------------------------------------------------------

@needs_sample
def test_output_naming_a_folder_is_refused(sample, capsys):
    r = invoke("estimate", ["truth", sample / "truth_bounces.csv", "-o",
                            str(sample / "newdir") + "/"], capsys)
    assert_refused(r, "newdir/", "names a folder")
    assert not (sample / "newdir").exists()


@needs_sample
def test_preview_must_be_png(sample, capsys):
    before = snapshot(sample)
    r = invoke("report", ["compare", sample / "truth_trajectory.csv", "--bounces",
                          sample / "truth_bounces.csv", "-o", sample / "r.pdf",
                          "--preview", sample / "p.pdf"], capsys)
    assert_refused(r, "--preview", "p.pdf", "PNG", before=before, folders=(sample,))


@needs_sample
def test_merge_checks_the_existing_file_before_the_video(sample, capsys):
    """The existing table is read first: its error comes at once, not after the analysis
    (the video here is no video, which the analysis would report)."""
    (sample / "bad.csv").write_text("throw,bounce\n1,1\n")
    (sample / "not-a-video.mp4").write_text("text\n")
    before = snapshot(sample)
    r = invoke("annotate", ["bounces", sample / "not-a-video.mp4", "--grid",
                            sample / "grid.json", "-o", sample / "bad.csv", "--merge"], capsys)
    assert_refused(r, "bad.csv", "missing column", before=before, folders=(sample,))


def _catches_sigterm(pid: int) -> bool:
    """Whether the process has its own SIGTERM handler yet (Python installs none by default:
    hitme.entry's is the first thing a console script does)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    mask = next((ln.split()[1] for ln in status.splitlines() if ln.startswith("SigCgt:")), "0")
    return bool(int(mask, 16) & (1 << (signal.SIGTERM - 1)))


def test_sigint_while_the_tool_is_still_importing_is_one_line(tmp_path):
    """A Ctrl+C in a console script's first half second (imports, before the command runs)."""
    script = Path(sys.executable).with_name("annotate")
    if not script.exists() or not Path("/proc/self/status").exists():
        pytest.skip("needs the installed console script and /proc")
    proc = subprocess.Popen([str(script), "bounces", str(SAMPLE / "overhead.mp4"), "--grid",
                             str(SAMPLE / "grid.json"), "-o", str(tmp_path / "b.csv")],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 30
    while not _catches_sigterm(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.001)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err == "annotate: aborted\n" and out == ""
    assert list(tmp_path.iterdir()) == []
