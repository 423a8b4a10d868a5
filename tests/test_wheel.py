"""The wheel works anywhere: built, installed into a fresh venv, run from outside the repository.

What is tested: ``pip wheel`` builds the package from a copy of its sources (pyproject.toml,
README.md and the nine packages, nothing else); the wheel is installed into a new virtual
environment, and every console script does its main job — the README's example commands — on
a copy of the bundled sample in a temporary folder, with the fresh venv's ``bin`` first on
PATH and no PYTHONPATH. Default data files (the colour histogram, the review page, the JSON
Schemas) must therefore come from the installed package.

The choice that keeps it to about a minute: the fresh venv (``--without-pip``, made from the
base interpreter, so it sees no site-packages of its own but the wheel's) reaches the
dependencies — numpy, OpenCV, PyAV, ... and pip itself — through one ``.pth`` line naming the
test venv's site-packages directory. A directory named in a ``.pth`` file is only appended to
``sys.path``: the ``.pth`` files inside it are *not* run, so the editable install of hitme
there (``__editable__.hitme-*.pth`` and its import finder) stays inactive, and nothing of the
repository is importable except through the wheel; the test checks that every package of the
project is imported from the fresh venv. The wheel is built without build isolation when the
test venv has the backend (the ``test`` extra brings setuptools >= 77), so no index is needed.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from conftest import TINY_SCENE

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hitme", "grid", "annotate", "estimate", "reports", "track", "avoid", "simulate",
            "campaign")
SCRIPTS = ("grid", "annotate", "estimate", "report", "track", "avoid", "simulate", "campaign")


def _backend_available() -> bool:
    try:
        from importlib.metadata import version

        return int(version("setuptools").split(".")[0]) >= 77
    except Exception:  # noqa: BLE001 - no backend: build with isolation
        return False


def _sources(dest: Path) -> Path:
    """A copy of what the wheel is built from (no tests, data, benchmarks or build leftovers)."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, dest / name)
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, dest / pkg, ignore=ignore)
    return dest


@pytest.fixture(scope="module")
def fresh(tmp_path_factory) -> Path:
    """A fresh venv with only the wheel installed (dependencies through a .pth line)."""
    if importlib.util.find_spec("pip") is None:
        pytest.skip("pip is not installed")
    tmp = tmp_path_factory.mktemp("wheel")
    (tmp / "src").mkdir()
    src = _sources(tmp / "src")
    build = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp / "dist"),
             str(src)]
    if _backend_available():
        build.insert(5, "--no-build-isolation")
    p = subprocess.run(build, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    wheel, = (tmp / "dist").glob("hitme-*.whl")
    venv = tmp / "venv"
    base = getattr(sys, "_base_executable", sys.executable)
    subprocess.run([base, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                          capture_output=True, text=True, check=True).stdout.strip()
    Path(site, "_test_dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    p = subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "--no-index", "-q",
                        str(wheel)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return venv


def _env(venv: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    return env


def test_nothing_of_the_repository_is_importable_but_the_wheel(fresh, tmp_path):
    code = ("import importlib.util, json, sys; "
            f"print(json.dumps({{n: importlib.util.find_spec(n).origin for n in {PACKAGES!r}}}))")
    p = subprocess.run([str(fresh / "bin" / "python"), "-c", code], cwd=tmp_path,
                       env=_env(fresh), capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    origins = json.loads(p.stdout)
    for name, origin in origins.items():
        assert Path(origin).is_relative_to(fresh), (name, origin)
    for script in SCRIPTS:
        assert (fresh / "bin" / script).exists(), script


def _sh(venv: Path, cwd: Path, *argv) -> str:
    p = subprocess.run([str(a) for a in argv], cwd=cwd, env=_env(venv), capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, f"{' '.join(map(str, argv))}: exit {p.returncode}\n{p.stderr}"
    assert "Traceback" not in p.stderr, p.stderr
    return p.stdout


def test_the_readme_commands_run_from_a_folder_outside_the_repository(fresh, tmp_path):
    work = tmp_path / "work"
    shutil.copytree(ROOT / "data" / "sample", work / "sample")
    s = work / "sample"
    sh = lambda *argv: _sh(fresh, work, *argv)  # noqa: E731

    assert "bound (eq. 13)" in sh("grid", "design", "--fps", "30")
    sh("grid", "render", "--size", "0.4", "--cells", "4", "--tag-size", "0.05", "--tag-every",
       "2", "-o", "floor/")
    assert (work / "floor" / "grid.pdf").exists()
    (work / "tiny.toml").write_text(TINY_SCENE)
    sh("simulate", "experiment", "-o", "exp", "--config", "tiny.toml", "--seed", "2")
    assert (work / "exp" / "webcam.mp4").exists()

    sh("annotate", "bounces", s / "overhead.mp4", "--grid", s / "grid.json", "--camera",
       s / "overhead_camera.yaml", "-o", "bounces.csv")
    (work / "decisions.csv").write_text("throw,bounce,action,t_s,x_m,y_m\n")
    sh("annotate", "review", "bounces.csv", "--decisions", "decisions.csv", "-o",
       "reviewed.csv")
    # the default colour histogram comes from the installed package (issue 17's first bug)
    sh("track", "run", s / "webcam.mp4", "--camera", s / "webcam_camera.yaml", "-o", "run.csv")
    sh("estimate", "truth", "bounces.csv", "--at", "run.csv", "-o", "truth.csv")
    sh("report", "compare", "run.csv", "--bounces", "bounces.csv", "--camera",
       s / "webcam_camera.yaml", "--time-offset", "0", "--bootstrap", "50", "-o", "report.pdf",
       "--table", "table.md")
    assert (work / "report.pdf").stat().st_size > 10_000
    assert (work / "table.md").read_text().count("|") > 20
    assert "Table 1" in sh("avoid", "compare", "--trajectories", "2000",
                           "--baseline-trajectories", "100")
    (work / "campaign.toml").write_text(
        '[defaults.trackers.paper]\n\n[[experiment]]\nname = "sample"\n'
        'overhead_video = "sample/overhead.mp4"\ngrid = "sample/grid.json"\n'
        'overhead_camera = "sample/overhead_camera.yaml"\nwebcam_video = "sample/webcam.mp4"\n'
        'webcam_camera = "sample/webcam_camera.yaml"\n')
    plan = json.loads(sh("campaign", "run", "campaign.toml", "-o", "out", "--dry-run",
                         "--json"))
    assert "sample/annotate" in plan["to_run"] and "sample/report" in plan["to_run"]
    schema = sh(fresh / "bin" / "python", "-c",
                "from hitme.schemas import json_schema; print(json_schema('grid')['title'])")
    assert schema.strip() == "grid.json"
    for script in SCRIPTS:
        assert sh(script, "--version").strip() == f"{script} (hitme) 0.1.0"
