"""The conventions every console script keeps, checked on every command and subcommand.

Walks the click tree of all eight tools in this process (``hitme.cli.apply_conventions`` is
what ``hitme.cli.run`` applies): every option has help text; -h/--help, --version,
-q/--quiet and -v/--verbose exist and work everywhere; renamed options still take their old,
hidden name with one warning line; ``-o -`` writes the single output to stdout.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import click
import pandas as pd
import pytest
from clitools import TOOLS, assert_refused, invoke, snapshot

import hitme
from hitme.ballistics import DEFAULT_BALL_DIAMETER_M
from hitme.cli import RenamedOption, apply_conventions, progress
from hitme.schemas import TRUTH_COLUMNS

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "data" / "sample"
UNIT_SUFFIXES = ("-s", "-px", "-m", "-rad", "-deg", "-hz")


def _walk(cmd: click.Command, path: tuple[str, ...]):
    yield path, cmd
    if isinstance(cmd, click.Group):
        for name, sub in sorted(cmd.commands.items()):
            yield from _walk(sub, (*path, name))


def _commands():
    found = []
    for prog, module in TOOLS.items():
        cli = apply_conventions(importlib.import_module(module).cli)
        found += [(path, cmd) for path, cmd in _walk(cli, (prog,))]
    return found


def _ctx(cmd: click.Command, name: str) -> click.Context:
    return click.Context(cmd, info_name=name, **cmd.context_settings)


COMMANDS = _commands()
IDS = [" ".join(p) for p, _ in COMMANDS]


def test_the_walk_sees_every_tool_and_their_subcommands():
    assert {p[0] for p, _ in COMMANDS} == set(TOOLS)
    assert len(COMMANDS) >= 28, IDS  # 8 groups, 20 commands (track calibrate is a group)
    for needed in ("annotate bounces", "annotate review", "track calibrate ball", "track run",
                   "estimate truth", "report compare", "campaign run", "simulate experiment",
                   "grid render", "grid validate", "avoid decide"):
        assert needed in IDS


@pytest.mark.parametrize("path, cmd", COMMANDS, ids=IDS)
def test_every_option_has_help_text(path, cmd):
    ctx = _ctx(cmd, path[-1])
    missing = [p.opts for p in cmd.get_params(ctx)
               if isinstance(p, click.Option) and not p.hidden and not (p.help or "").strip()]
    assert not missing, f"{' '.join(path)}: options without help: {missing}"


@pytest.mark.parametrize("path, cmd", COMMANDS, ids=IDS)
def test_every_command_has_help_version_quiet_verbose(path, cmd):
    ctx = _ctx(cmd, path[-1])
    opts = {o for p in cmd.get_params(ctx) for o in p.opts}
    for needed in ("-h", "--help", "--version", "-q", "--quiet", "-v", "--verbose"):
        assert needed in opts, f"{' '.join(path)} lacks {needed}"


@pytest.mark.parametrize("path, cmd", COMMANDS, ids=IDS)
def test_h_and_help_print_the_help_and_exit_0(path, cmd, capsys):
    prog, *sub = path
    for flag in ("-h", "--help"):
        r = invoke(prog, [*sub, flag], capsys)
        assert r.code == 0, r.err
        assert r.out.startswith(f"Usage: {' '.join(path)}"), r.out[:200]
        assert "--quiet" in r.out and "--version" in r.out


@pytest.mark.parametrize("prog", sorted(TOOLS))
def test_version_on_the_group_and_on_a_subcommand(prog, capsys):
    sub = next(p[1:] for p, c in COMMANDS if p[0] == prog and not isinstance(c, click.Group))
    for argv in (["--version"], [*sub, "--version"]):
        r = invoke(prog, argv, capsys)
        assert (r.code, r.out, r.err) == (0, f"{prog} (hitme) {hitme.__version__}\n", ""), argv


RENAMED = [(path, p) for path, cmd in COMMANDS for p in cmd.params if isinstance(p, RenamedOption)]


def test_the_renamed_options():
    """The list of renamed options (README, "The tools"): units in their names."""
    got = {(" ".join(path), p.opts[0], p.old_names) for path, p in RENAMED}
    assert got == {
        ("grid design", "--timing-error-s", ("--timing-error",)),
        ("grid design", "--flight-time-s", ("--flight-time",)),
        ("grid design", "--camera-fov-deg", ("--camera-fov",)),
        ("grid evaluate", "--timing-error-s", ("--timing-error",)),
        ("grid evaluate", "--flight-time-s", ("--flight-time",)),
        ("grid validate", "--timing-error-s", ("--timing-error",)),
        ("grid validate", "--flight-time-s", ("--flight-time",)),
        ("annotate bounces", "--exposure-s", ("--exposure",)),
        ("annotate bounces", "--keyframe-every-s", ("--keyframe-every",)),
        ("annotate bounces", "--max-drift-px", ("--max-drift",)),
        ("annotate review", "--click-sigma-m", ("--click-sigma",)),
        ("estimate truth", "--dtau-s", ("--dtau",)),
        ("estimate truth", "--max-flight-s", ("--max-flight",)),
        ("track calibrate ball", "--depth-m", ("--depth",)),
        ("track calibrate chessboard", "--square-m", ("--square",)),
        ("track run", "--sigma-r-px", ("--sigma-r",)),
        ("track run", "--sigma-centre-px", ("--sigma-centre",)),
        ("track run", "--max-gap-s", ("--max-gap",)),
        ("avoid compare", "--theta-rad", ("--theta",)),
        ("avoid decide", "--theta-rad", ("--theta",)),
        ("avoid decide", "--reaction-time-s", ("--reaction-time",)),
    }
    assert all(p.opts[0].endswith(UNIT_SUFFIXES) for _, p in RENAMED)


@pytest.mark.parametrize("path, option", RENAMED,
                         ids=[f"{' '.join(p)} {o.opts[0]}" for p, o in RENAMED])
def test_an_old_name_is_hidden_still_works_and_warns_once(path, option, capsys):
    cmd = dict(COMMANDS)[path]
    help_text = cmd.get_help(_ctx(cmd, path[-1]))
    for old in option.old_names:
        assert f"{old} " not in help_text and f"{old}\n" not in help_text and option.opts[0] in help_text
    new = cmd.make_context(path[-1], [option.opts[0], "0.5"], resilient_parsing=True).params
    assert capsys.readouterr().err == ""
    old = cmd.make_context(path[-1], [option.old_names[0], "0.5"], resilient_parsing=True).params
    err = capsys.readouterr().err.splitlines()
    assert old == new and old[option.name] == pytest.approx(0.5)
    assert len(err) == 1 and ": warning:" in err[0], err
    assert option.old_names[0] in err[0] and option.opts[0] in err[0]


def test_an_old_name_gives_the_same_result_end_to_end(capsys):
    base = ["evaluate", "--size", "4", "--cells", "40", "--fps", "30", "--json"]
    new = invoke("grid", [*base, "--flight-time-s", "0.8"], capsys)
    old = invoke("grid", [*base, "--flight-time", "0.8"], capsys)
    assert new.code == old.code == 0 and new.out == old.out and new.err == ""
    assert old.err == ("grid evaluate: warning: --flight-time is deprecated: it is now "
                       "--flight-time-s (the old name goes in the next version)\n")
    assert '"flight_time_s": 0.8' in new.out


def test_old_and_new_name_together_are_refused(capsys):
    r = invoke("grid", ["evaluate", "--size", "4", "--cells", "40", "--fps", "30",
                        "--flight-time-s", "0.8", "--flight-time", "0.9"], capsys)
    assert_refused(r, "--flight-time-s", "--flight-time")


WIDE = ["design", "--fps", "30", "--camera-resolution", "1920x1080", "--camera-height", "0.5"]


def test_quiet_drops_warnings_not_results_nor_errors(capsys):
    loud = invoke("grid", WIDE, capsys)
    assert loud.code == 0 and "grid design: warning: framing the grid" in loud.err
    for argv in (["-q", *WIDE], [*WIDE, "--quiet"]):
        quiet = invoke("grid", argv, capsys)
        assert (quiet.code, quiet.out, quiet.err) == (0, loud.out, ""), argv
    err = invoke("grid", ["-q", "evaluate", "--size", "-1", "--cells", "40", "--fps", "30"],
                 capsys)
    assert_refused(err, "--size")


def test_quiet_silences_the_deprecation_warning_too(capsys):
    r = invoke("avoid", ["decide", "-q", "--position", "0", "2", "0.5", "--velocity", "0",
                         "-5", "1.5", "--theta", "0.3", "--json"], capsys)
    assert r.code == 0 and r.err == "" and '"triggered"' in r.out


def test_verbose_says_every_option_and_its_source_on_stderr(capsys):
    plain = invoke("grid", ["evaluate", "--size", "4", "--cells", "40", "--fps", "30"], capsys)
    loud = invoke("grid", ["-v", "evaluate", "--size", "4", "--cells", "40", "--fps", "30"],
                  capsys)
    assert loud.code == 0 and loud.out == plain.out and plain.err == ""
    lines = loud.err.splitlines()
    assert "grid evaluate: size = 4.0 (commandline)" in lines
    assert "grid evaluate: g = 9.81 (default)" in lines
    assert lines[-1].startswith("grid evaluate: done in ")


def test_quiet_and_verbose_exclude_each_other(capsys):
    r = invoke("grid", ["-q", "evaluate", "-v", "--size", "4", "--cells", "40", "--fps", "30"],
               capsys)
    assert_refused(r, "--quiet", "--verbose")


def test_progress_bars_are_off_with_quiet_and_without_a_terminal(monkeypatch, capsys):
    @click.command()
    def count() -> None:
        for _ in progress(range(3), desc="items"):
            pass

    apply_conventions(count)
    from hitme.cli import run

    assert run(count, "count", []) == 0
    assert capsys.readouterr().err == ""  # stderr is not a terminal under pytest
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert run(count, "count", []) == 0
    assert "items" in capsys.readouterr().err
    assert run(count, "count", ["-q"]) == 0
    assert capsys.readouterr().err == ""


@pytest.fixture(scope="module")
def bounces() -> Path:
    return SAMPLE / "truth_bounces.csv"


def test_o_dash_writes_the_truth_to_stdout_and_no_file(bounces, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    r = invoke("estimate", ["truth", bounces, "--rate", "50", "-o", "-"], capsys)
    assert r.code == 0, r.err
    assert list(tmp_path.iterdir()) == []
    assert r.out.splitlines()[0].split(",")[:len(TRUTH_COLUMNS)] == list(TRUTH_COLUMNS)
    f = invoke("estimate", ["truth", bounces, "--rate", "50", "-o", tmp_path / "t.csv"], capsys)
    assert f.code == 0 and (tmp_path / "t.csv").read_text() == r.out


def test_o_dash_beside_json_and_where_not_supported_is_refused(bounces, tmp_path, capsys,
                                                               monkeypatch):
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path)
    r = invoke("estimate", ["truth", bounces, "-o", "-", "--json"], capsys)
    assert_refused(r, "-o -", "--json", before=before, folders=(tmp_path,))
    r = invoke("grid", ["validate", "--size", "4", "--cells", "40", "--fps", "30",
                        "--throws", "10", "--plot", "-"], capsys)
    assert_refused(r, "-: ", "standard output", before=before, folders=(tmp_path,))


def test_o_dash_from_the_console_script_pipes(bounces, tmp_path):
    """Through a real pipe (stdout a file descriptor, not pytest's capture)."""
    exe = Path(sys.executable).with_name("estimate")
    if not exe.exists():
        pytest.skip("console scripts not installed")
    p = subprocess.run([str(exe), "truth", str(bounces), "--rate", "20", "-o", "-"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    table = pd.read_csv(__import__("io").StringIO(p.stdout))
    assert len(table) > 10 and list(tmp_path.iterdir()) == []


def test_estimate_truth_defaults_to_the_one_ball_diameter(bounces, tmp_path, capsys):
    r = invoke("estimate", ["truth", bounces, "--rate", "20", "-o", tmp_path / "t.csv"], capsys)
    assert r.code == 0 and r.err == ""
    truth = pd.read_csv(tmp_path / "t.csv")
    assert (truth["centre_height_m"] == 0.5 * DEFAULT_BALL_DIAMETER_M).all()


def test_estimate_truth_warns_when_the_centre_is_put_on_the_floor(bounces, tmp_path, capsys):
    r = invoke("estimate", ["truth", bounces, "--rate", "20", "--centre-height", "0",
                            "-o", tmp_path / "t.csv"], capsys)
    assert r.code == 0
    assert r.err.count("warning:") == 1 and "centre on the floor" in r.err
    assert (pd.read_csv(tmp_path / "t.csv")["centre_height_m"] == 0).all()
    r = invoke("estimate", ["truth", bounces, "--ball-diameter", "0.2", "--centre-height", "0",
                            "-o", tmp_path / "u.csv"], capsys)
    assert_refused(r, "--ball-diameter", "--centre-height")


def test_one_default_ball_diameter_for_every_command():
    defaults = {(" ".join(path), p.default) for path, cmd in COMMANDS for p in cmd.params
                if p.name in {"ball_diameter", "ball_diameter_m"}}
    assert {d for _, d in defaults} <= {DEFAULT_BALL_DIAMETER_M, None}, defaults
    none = {c for c, d in defaults if d is None}
    assert none == {"report compare"}  # the default applies with --bounces only (a flag of its
    # own would be refused with --truth); tested in test_report_ball_default below


def test_report_compare_takes_the_default_ball_diameter_with_bounces(capsys):
    from reports.cli import cli

    apply_conventions(cli)
    help_text = cli.commands["compare"].get_help(_ctx(cli.commands["compare"], "compare"))
    assert f"[default with --bounces: {DEFAULT_BALL_DIAMETER_M}]" in " ".join(help_text.split())
    # The default lives in the library, so every caller gets it (campaign's pooling builds
    # its config from the options without running the command).
    from reports.compare import CompareConfig, config_from_options

    cfg = CompareConfig(runs=(SAMPLE / "run.csv",), bounces=SAMPLE / "truth_bounces.csv")
    assert cfg.ball_diameter_m == DEFAULT_BALL_DIAMETER_M
    params = cli.commands["compare"].make_context(
        "compare", ["x.csv", "--bounces", str(SAMPLE / "truth_bounces.csv"), "-o", "r.pdf"]).params
    assert config_from_options(params).ball_diameter_m == DEFAULT_BALL_DIAMETER_M


def test_users_never_see_design_md():
    hits = subprocess.run(["git", "grep", "-n", "DESIGN.md", "--", "*.py", "*.md", "*.html",
                           "*.js", "*.toml", "*.sh", ":!tests/test_cli_conventions.py"],
                          cwd=ROOT, capture_output=True, text=True)
    if hits.returncode not in (0, 1):
        pytest.skip("not a git checkout")
    assert hits.stdout == ""


@pytest.mark.parametrize("prog, argv, desc", [
    ("track", ["run", SAMPLE / "webcam.mp4", "--camera", SAMPLE / "webcam_camera.yaml",
               "--stop", "15", "-o", "run.csv"], "frames"),
    ("grid", ["validate", "--size", "4", "--cells", "40", "--fps", "30", "--throws", "1000"],
     "throws"),
    ("estimate", ["truth", SAMPLE / "truth_bounces.csv", "--rate", "20", "--drag", "0.02",
                  "--check-mc", "20", "-o", "truth.csv"], "Monte Carlo"),
], ids=["track run", "grid validate", "estimate truth --check-mc"])
def test_long_commands_show_a_progress_bar_on_a_terminal_only(prog, argv, desc, tmp_path,
                                                             monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    off = invoke(prog, argv, capsys)
    assert off.code == 0 and desc not in off.err  # stderr is not a terminal under pytest
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    on = invoke(prog, [*argv, "--force"] if "-o" in argv else argv, capsys)
    assert on.code == 0 and f"{desc}:" in on.err, on.err
    quiet = invoke(prog, [*argv, "--force", "-q"] if "-o" in argv else [*argv, "-q"], capsys)
    assert quiet.code == 0 and desc not in quiet.err and quiet.out == on.out


@pytest.mark.parametrize("given, expected", [(None, "1"), ("2", "2")])
def test_console_scripts_run_blas_on_one_thread_unless_told(given, expected):
    # hitme.entry sets the BLAS thread count before the tool (and numpy) is imported, and
    # leaves a count the environment already states.
    code = ("import os, sys, types\n"
            "import hitme.entry as e\n"
            "sys.modules['fake_tool'] = types.SimpleNamespace(main=lambda: print("
            "os.environ['OPENBLAS_NUM_THREADS'], os.environ['MKL_NUM_THREADS'],"
            " 'numpy' in sys.modules))\n"
            "e.TOOLS['grid'] = 'fake_tool'\n"
            "e._start('grid')\n")
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout.split()
    assert out == [expected, "1", "False"]
