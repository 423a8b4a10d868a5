"""campaign run on two simulated experiments: the single commands' results, on a real Dask cluster.

One sequence of runs on the same output folder, each a fixture building on the last:

1. ``first_run``: a real ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, the
   campaign run against ``--scheduler``, one worker (and the tool it runs) killed mid-run;
   every output compared with the single commands typed by hand (``reference``);
2. ``second_run``: nothing changed, no stage runs;
3. ``changed_run``: one experiment's webcam camera file changed (only its tracks and report
   run again) and a third experiment with a corrupt video added (it fails alone, with the
   tool's one-line reason; its dependants are skipped), on a LocalCluster;
4. ``resumed_run``: a stage left ``running`` by a killed run is redone, and only it;
5. ``merged_run``: a person's manual row in bounces.csv survives ``--force annotate``.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pandas as pd
import pytest

from campaign.cli import cli
from hitme.cli import run
from simulate.campaign import write_campaign

BIN = Path(sys.executable).parent
# Cheap footage (no noise, no blur, no audio track): these tests are about the campaign.
FAST_SCENE = """
[overhead]
supersample = 2
blur_samples = 1
noise_sigma = 0.0
[webcam]
supersample = 2
blur_samples = 1
noise_sigma = 0.0
distractors = 0
clutter = 0
[audio]
enabled = false
"""
TIMING_KEYS = {"detect_fps"}  # the tools' own throughput figures: never equal twice


@pytest.fixture(scope="module")
def sim(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("campaign")
    (root / "fast.toml").write_text(FAST_SCENE, encoding="utf-8")
    write_campaign(root / "sim", 2, seed=1, throws=1, config=root / "fast.toml",
                   trackers=("paper", "gravity"))
    # exp02 scores the paper's tracker only (the pooled gravity column is exp01's alone)
    manifest = root / "sim" / "campaign.toml"
    text = manifest.read_text()
    assert text.endswith("ball_diameter_m = 0.17\n")
    # ... and has a person's review: bounce 2 moved onto its true floor point
    truth = pd.read_csv(root / "sim" / "exp02" / "truth_bounces.csv").iloc[1]
    (root / "sim" / "exp02" / "decisions.csv").write_text(
        f"throw,bounce,action,t_s,x_m,y_m\n1,2,move,,{float(truth.x_m)!r},{float(truth.y_m)!r}\n")
    manifest.write_text(text + 'trackers = { paper = {} }\ndecisions = "exp02/decisions.csv"\n')
    return root / "sim"


def _by_hand(exp: Path, folder: Path, gravity: bool, review: bool) -> None:
    """The chain typed by a person in ``folder`` (the commands of scripts/demo.sh)."""
    folder.mkdir(parents=True)

    def sh(*args: str, stdout: str | None = None) -> None:
        p = subprocess.run([str(BIN / args[0]), *args[1:]], cwd=folder, capture_output=True,
                           check=True)
        if stdout:
            (folder / stdout).write_bytes(p.stdout)

    sh("annotate", "bounces", str(exp / "overhead.mp4"), "--grid", str(exp / "grid.json"),
       "--camera", str(exp / "overhead_camera.yaml"), "--ball-diameter", "0.17",
       "-o", "bounces.csv", "--json", stdout="annotate.json")
    bounces = "bounces.csv"
    if review:
        sh("annotate", "review", "bounces.csv", "--decisions", str(exp / "decisions.csv"),
           "--video", str(exp / "overhead.mp4"), "-o", "reviewed.csv", "--json",
           stdout="review.json")
        bounces = "reviewed.csv"
    sh("estimate", "truth", bounces, "--ball-diameter", "0.17", "-o", "truth.csv",
       "--json", "--rate", "200", stdout="estimate.json")
    cam = str(exp / "webcam_camera.yaml")
    sh("track", "run", str(exp / "webcam.mp4"), "--camera", cam, "--ball-diameter", "0.17",
       "-o", "run_paper.csv", "--json", stdout="track_paper.json")
    runs = ["run_paper.csv"]
    if gravity:
        sh("track", "run", str(exp / "webcam.mp4"), "--camera", cam, "--ball-diameter", "0.17",
           "-o", "run_gravity.csv", "--json", "--filter", "gravity", stdout="track_gravity.json")
        runs.append("run_gravity.csv")
    sh("report", "compare", *runs, "--bounces", bounces,
       "--ball-diameter", "0.17", "--camera", cam, "-o", "report.pdf", "--json-out",
       "metrics.json", "--table", "table.md")


@pytest.fixture(scope="module")
def reference(sim, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("by_hand")
    with ThreadPoolExecutor(2) as pool:
        list(pool.map(lambda n: _by_hand(sim / n, root / n, n == "exp01", n == "exp02"),
                      ["exp01", "exp02"]))
    return root


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(p: subprocess.Popen) -> None:
    """End a process we started, and its process group (the tools it runs)."""
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGTERM)
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(15)


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """A real scheduler and two single-threaded workers on loopback (subprocesses)."""
    from distributed import Client

    log = tmp_path_factory.mktemp("dask")
    address = f"tcp://127.0.0.1:{_free_port()}"
    dask = str(BIN / "dask")
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port",
                               address.rsplit(":", 1)[1], "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=open(log / "scheduler.log", "wb"),
                              start_new_session=True)]
    try:
        for i in range(2):
            # no nanny: the worker process is the one killed (and the tool it runs with it)
            procs.append(subprocess.Popen(
                [dask, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                 "--host", "127.0.0.1", "--name", f"w{i}"], stdout=subprocess.DEVNULL,
                stderr=open(log / f"worker{i}.log", "wb"), start_new_session=True))
        with Client(address, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
        yield address, procs[1:]
    finally:
        for p in reversed(procs):
            _stop(p)


def _running_records(out: Path) -> list[dict]:
    recs = []
    for p in out.glob("*/.campaign/*.json"):
        try:
            d = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if d.get("status") == "running":
            recs.append({**d, "experiment": p.parent.parent.name})
    return recs


@pytest.fixture(scope="module")
def first_run(sim, reference, dask_cluster, tmp_path_factory):
    address, workers = dask_cluster
    out = tmp_path_factory.mktemp("out")
    proc = subprocess.Popen([str(BIN / "campaign"), "run", str(sim / "campaign.toml"), "-o",
                             str(out), "--scheduler", address, "--json", "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    killed = None
    try:
        by_pid = {w.pid: w for w in workers}
        deadline = time.monotonic() + 300
        while killed is None and proc.poll() is None and time.monotonic() < deadline:
            for rec in _running_records(out):
                pid = int(rec["reason"].rsplit(":", 1)[1])
                if pid in by_pid:
                    os.killpg(pid, signal.SIGKILL)  # the worker and the tool it is running
                    by_pid[pid].wait(15)
                    killed = (pid, rec["experiment"], rec["stage"])
                    break
            time.sleep(0.05)
        stdout, stderr = proc.communicate(timeout=900)
    finally:
        _stop(proc)
    return out, proc.returncode, json.loads(stdout), stderr.decode(), killed


def _same_json(a, b, path="") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for k in a:
            if k not in TIMING_KEYS:
                _same_json(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same_json(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12), (path, a, b)
    else:
        assert a == b, (path, a, b)


def _assert_like_by_hand(out: Path, reference: Path, names=("exp01", "exp02")) -> None:
    for name in names:
        for ref in sorted((reference / name).iterdir()):
            got = out / name / ref.name
            assert got.is_file(), got
            if ref.suffix == ".json":
                _same_json(json.loads(ref.read_text()), json.loads(got.read_text()), ref.name)
            else:  # CSV, Markdown, PDF: the same bytes
                assert got.read_bytes() == ref.read_bytes(), got


def _statuses(summary: dict) -> dict[tuple[str, str], str]:
    return {(e["name"], s["stage"]): s["status"] for e in summary["experiments"]
            for s in e["stages"]}


def test_a_worker_killed_mid_run_loses_and_duplicates_nothing(first_run, reference):
    out, code, summary, stderr, killed = first_run
    assert killed is not None, "no stage was seen running on a worker"
    assert code == 0, stderr
    stages = [(e["name"], s["stage"]) for e in summary["experiments"] for s in e["stages"]]
    # annotate, review (exp02), estimate, 2 + 1 tracks, report
    assert len(stages) == len(set(stages)) == 10
    assert set(_statuses(summary).values()) == {"ran"}
    pid, experiment, stage = killed
    redone = next(s for e in summary["experiments"] if e["name"] == experiment
                  for s in e["stages"] if s["stage"] == stage)
    assert redone["status"] == "ran" and not redone["worker"].endswith(f":{pid}")
    assert not list(out.glob("*/.*.tmp")), "a killed tool's temporary file was left"
    b = pd.read_csv(out / "exp01" / "bounces.csv")
    assert not b.duplicated(["throw", "bounce"]).any()


def test_outputs_are_those_of_the_single_commands(first_run, reference):
    out = first_run[0]
    _assert_like_by_hand(out, reference)
    report = json.loads((out / "campaign.json").read_text())
    assert report["experiments"] == ["exp01", "exp02"]
    assert report["trackers"] == ["paper", "gravity"]
    for t, exps in (("paper", ("exp01", "exp02")), ("gravity", ("exp01",))):
        assert list(report["table4"][t]["experiments"]) == list(exps)
        for e in exps:  # the experiment columns are report compare's numbers
            m = json.loads((reference / e / "metrics.json").read_text())["runs"][f"run_{t}"]
            assert report["table4"][t]["experiments"][e]["position_error"]["value"] == \
                m["position_error"]
        pooled = report["table4"][t]["pooled"]
        assert pooled["n_throws"]["value"] == len(exps) and pooled["n"]["value"] == sum(
            report["table4"][t]["experiments"][e]["n"]["value"] for e in exps)
    assert report["paired_differences"][0]["a"] == "paper"
    assert set(report["truth_error"]) == {"exp01", "exp02"}
    assert report["annotation_quality"]["exp01"]["tags"] > 0
    md = (out / "campaign.md").read_text()
    assert "## Table 4 — tracker `paper`" in md and "| metric | unit | exp01 | exp02 | pooled |" in md
    assert "- exp02: " in md and "(1 manual after review" in md
    assert (out / "campaign.pdf").read_bytes().startswith(b"%PDF")


@pytest.fixture(scope="module")
def second_run(first_run, sim):
    out = first_run[0]
    code = run(cli, "campaign", ["run", str(sim / "campaign.toml"), "-o", str(out), "--json",
                                 "-q"])
    return out, code


def test_a_second_run_with_nothing_changed_runs_no_stage(second_run, sim, capsys):
    out, code = second_run
    assert code == 0
    summary = json.loads((out / ".campaign" / "last-run.json").read_text())
    assert summary["tasks_submitted"] == 0 and summary["stages"]["ran"] == 0
    assert set(_statuses(summary).values()) == {"cached"}
    assert summary["campaign_report"]["status"] == "cached"
    capsys.readouterr()
    assert run(cli, "campaign", ["run", str(sim / "campaign.toml"), "-o", str(out), "--dry-run",
                                 "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["to_run"] == [] and len(plan["cached"]) == 10


BAD_EXPERIMENT = """
[[experiment]]
name = "exp03"
overhead_video = "exp03/overhead.mp4"
grid = "exp01/grid.json"
overhead_camera = "exp01/overhead_camera.yaml"
webcam_camera = "exp01/webcam_camera.yaml"
runs = {{ paper = "{run}" }}
"""


@pytest.fixture(scope="module")
def changed_run(second_run, sim, reference):
    out = second_run[0]
    cam = sim / "exp02" / "webcam_camera.yaml"
    text = cam.read_text()
    assert "data: [ 560., 0., 319.5, 0., 560.," in text
    cam.write_text(text.replace("data: [ 560., 0., 319.5, 0., 560.,",
                                "data: [ 566., 0., 319.5, 0., 566.,"))
    (sim / "exp03").mkdir()
    # a corrupt video: the first 4 kB of a real one
    (sim / "exp03" / "overhead.mp4").write_bytes((sim / "exp01" / "overhead.mp4").read_bytes()[:4096])
    manifest = sim / "campaign3.toml"
    manifest.write_text((sim / "campaign.toml").read_text() + BAD_EXPERIMENT.format(
        run=reference / "exp01" / "run_paper.csv"))
    code = run(cli, "campaign", ["run", str(manifest), "-o", str(out), "--workers", "1",
                                 "--json", "-q"])
    return out, code, json.loads((out / ".campaign" / "last-run.json").read_text())


def test_a_corrupt_video_fails_its_own_chain_only(changed_run):
    out, code, summary = changed_run
    assert code == 1
    st = _statuses(summary)
    assert st[("exp03", "annotate")] == "failed"
    assert st[("exp03", "estimate")] == st[("exp03", "report")] == "skipped"
    exp03 = next(e for e in summary["experiments"] if e["name"] == "exp03")
    assert exp03["reason"].startswith("annotate: error: ") and "overhead.mp4" in exp03["reason"]
    assert "\n" not in exp03["reason"]
    report = json.loads((out / "campaign.json").read_text())
    assert report["experiments"] == ["exp01", "exp02", "exp03"]
    assert "exp03" in report["failed"] and "exp03" not in report["table4"]["paper"]["experiments"]
    assert "exp03" in (out / "campaign.md").read_text()


def test_a_changed_camera_file_reruns_only_that_chain(changed_run, reference):
    out, _, summary = changed_run
    st = _statuses(summary)
    assert {k: v for k, v in st.items() if k[0] == "exp01"} == {
        ("exp01", s): "cached" for s in ("annotate", "estimate", "track-paper", "track-gravity",
                                         "report")}
    assert [s for (e, s), v in st.items() if e == "exp02" and v == "ran"] == [
        "track-paper", "report"]
    assert st[("exp02", "annotate")] == st[("exp02", "review")] == \
        st[("exp02", "estimate")] == "cached"
    # the new camera changed the runs; the untouched experiment is still as by hand
    assert (out / "exp02" / "run_paper.csv").read_bytes() != \
        (reference / "exp02" / "run_paper.csv").read_bytes()
    _assert_like_by_hand(out, reference, names=("exp01",))


@pytest.fixture(scope="module")
def resumed_run(changed_run, sim):
    out = changed_run[0]
    rec = out / "exp01" / ".campaign" / "estimate.json"
    d = json.loads(rec.read_text())
    rec.write_text(json.dumps({**d, "status": "running", "outputs": {}}))  # killed mid-stage
    code = run(cli, "campaign", ["run", str(sim / "campaign.toml"), "-o", str(out), "--serial",
                                 "--json", "-q"])
    return out, code, json.loads((out / ".campaign" / "last-run.json").read_text())


def test_a_killed_run_resumes_with_the_unfinished_stage(resumed_run, reference):
    out, code, summary = resumed_run
    assert code == 0
    ran = [k for k, v in _statuses(summary).items() if v == "ran"]
    assert ran == [("exp01", "estimate")]  # its output is unchanged: the report is cached
    _assert_like_by_hand(out, reference, names=("exp01",))


@pytest.fixture(scope="module")
def merged_run(resumed_run, sim):
    out = resumed_run[0]
    path = out / "exp01" / "bounces.csv"
    table = pd.read_csv(path)
    table.loc[1, ["x_m", "source"]] = [table.loc[1, "x_m"] + 0.01, "manual"]
    table.to_csv(path, index=False)
    manual = table.loc[1].copy()
    code = run(cli, "campaign", ["run", str(sim / "campaign.toml"), "-o", str(out), "--serial",
                                 "--force", "exp01:annotate", "--json", "-q"])
    return out, code, json.loads((out / ".campaign" / "last-run.json").read_text()), manual


def test_a_persons_manual_rows_survive_reannotation(merged_run):
    out, code, summary, manual = merged_run
    assert code == 0
    st = _statuses(summary)
    assert st[("exp01", "annotate")] == st[("exp01", "estimate")] == st[("exp01", "report")] \
        == "ran"
    assert st[("exp01", "track-paper")] == "cached" and st[("exp02", "annotate")] == "cached"
    table = pd.read_csv(out / "exp01" / "bounces.csv")
    kept = table[table["source"] == "manual"]
    assert len(kept) == 1 and kept["x_m"].iloc[0] == manual["x_m"]
    assert len(table) == 3  # the automatic row of the same bounce is not added back
