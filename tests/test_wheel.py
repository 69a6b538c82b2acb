"""shoal as a user of a released package gets it: a wheel, installed without -e, run from outside the source tree."""

import json
import os
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    build = [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--quiet", "-w", str(out)]
    done = subprocess.run([*build, "--no-build-isolation"], capture_output=True, text=True)
    if done.returncode != 0:  # no setuptools in this environment: let pip fetch it
        done = subprocess.run(build, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    (path,) = out.glob("shoal-*.whl")
    return path


def test_the_wheel_carries_every_package_and_the_shipped_policy(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for folder in ("shoal", "shoal/commands", "simhub", "simhub/wire", "agents", "agents/learn", "tracker", "replay"):
        assert f"{folder}/__init__.py" in names, folder
    assert "agents/policies/default.npz" in names
    assert "simhub/py.typed" in names
    sources = {p.relative_to(ROOT).as_posix() for d in ("shoal", "simhub", "agents", "tracker", "replay")
               for p in (ROOT / d).rglob("*.py")}  # fmt: skip
    assert sources <= names, sorted(sources - names)


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """A fresh venv with the wheel installed (no -e); its dependencies come from this environment's site-packages."""
    venv = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", str(wheel)], check=True)
    # A plain path line: the dependencies are found there, but this environment's .pth files (among them the
    # editable install of the source tree) are not run, so `shoal` can only come from the wheel.
    (purelib,) = Path(venv, "lib").glob("python3*/site-packages")
    (purelib / "deps-from-test-env.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    return py


def run(py: Path, cwd: Path, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run([str(py), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def test_the_installed_wheel_is_not_the_source_tree(installed, tmp_path):
    out = run(installed, tmp_path, "-c", "import shoal, agents, simhub.wire; print(shoal.__file__, agents.__file__)")
    assert out.returncode == 0, out.stderr
    assert str(ROOT) not in out.stdout and "site-packages" in out.stdout


def test_the_installed_wheel_runs_the_agent_and_a_short_demo(installed, tmp_path):
    shoal = installed.parent / "shoal"
    help_ = run(shoal, tmp_path, "agent", "--help")
    assert help_.returncode == 0 and "--watchdog" in help_.stdout, help_.stderr
    demo = run(shoal, tmp_path, "demo", "--fish", "2", "--steps", "50")
    assert demo.returncode == 0, demo.stderr[-2000:]
    assert (tmp_path / "shoal-demo.png").is_file() and (tmp_path / "shoal-demo.mcap").is_file()
    info = run(shoal, tmp_path, "replay", "info", "shoal-demo.mcap", "--json")
    assert info.returncode == 0 and json.loads(info.stdout)["fish"] == [0, 1], info.stderr
