"""The wheel as a user installs it: one import name, the scenarios inside, and the commands
working from any directory with the package installed non-editable."""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_FILES = {"paper.toml", "contested.toml", "contested_terrain.npy"}


def _source_copy(dest: Path) -> Path:
    """The files a build reads (pyproject, README, LICENSE, the mapped package folders), so
    the build leaves nothing in the checkout."""
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    folders = set(meta["tool"]["setuptools"]["package-dir"].values())
    dest.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        if (ROOT / name).exists():
            shutil.copy2(ROOT / name, dest / name)
    for folder in folders:
        shutil.copytree(
            ROOT / folder, dest / folder, ignore=shutil.ignore_patterns("__pycache__", "*.pyc")
        )
    return dest


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(the wheel, a fresh venv with it installed); the dependencies come from this venv."""
    base = tmp_path_factory.mktemp("wheel")
    src = _source_copy(base / "src")
    dist = base / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q"]
        + ["-w", str(dist), str(src)],
        check=True,
        timeout=300,
    )
    (wheel,) = dist.glob("archipel-*.whl")
    venv = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    # the dependencies: this venv's site-packages, after the fresh one on sys.path (a .pth
    # line only appends the folder: the editable install's own .pth there is not run)
    (Path(site) / "project_deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "-q"]
        + ["--no-deps", "--no-index", str(wheel)],
        check=True,
        timeout=300,
    )
    return wheel, venv


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return {**env, "PYTHONUNBUFFERED": "1"}


def _archipel(venv: Path, cwd: Path, *args: str, timeout: float = 300) -> str:
    """Run the venv's `archipel` in ``cwd``; its stdout (fails on a non-zero exit)."""
    r = subprocess.run(
        [str(venv / "bin" / "archipel"), *args],
        cwd=cwd,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert r.returncode == 0, (args, r.stdout, r.stderr)
    return r.stdout


def test_wheel_holds_one_import_name_and_the_scenarios(installed):
    wheel, _ = installed
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        (top,) = [n for n in names if n.endswith(".dist-info/top_level.txt")]
        assert z.read(top).decode().split() == ["archipel"]
    assert {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")} == {
        "archipel"
    }
    assert {f"archipel/scenarios/{f}" for f in SCENARIO_FILES} <= set(names)
    assert "archipel/cli/main.py" in names
    assert "archipel/experiment/reference/paper-best-known-plan.json" in names  # evaluate it


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_installed_commands_work_from_any_directory(installed, tmp_path):
    _, venv = installed
    where = subprocess.run(
        [str(venv / "bin" / "python"), "-c", "import archipel; print(archipel.__file__)"],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert Path(where).is_relative_to(venv), where  # the wheel's copy, not the checkout
    assert _archipel(venv, tmp_path, "--version").startswith("archipel, version ")
    assert _archipel(venv, tmp_path, "-V") == _archipel(venv, tmp_path, "--version")
    listed = json.loads(_archipel(venv, tmp_path, "scenarios", "--json"))
    assert {s["name"] for s in listed} >= {"paper", "contested"}
    assert all(s["description"] and Path(s["path"]).is_relative_to(venv) for s in listed)
    assert "paper" in _archipel(venv, tmp_path, "scenarios")
    _archipel(
        venv, tmp_path, "solve", "paper", "--generations", "3", "--population", "12",
        "--out", "solved", "--quiet",
    )  # fmt: skip
    assert (tmp_path / "solved" / "front.csv").is_file()
    _archipel(
        venv, tmp_path, "run", "contested", "--islands", "2", "--generations", "3",
        "--population", "12", "--migration-interval", "1", "--out", "ran", "--quiet",
    )  # fmt: skip
    assert (tmp_path / "ran" / "front.csv").is_file()
    assert "Usage: archipel experiment paper" in _archipel(
        venv, tmp_path, "experiment", "paper", "--help"
    )
    assert not (tmp_path / "results").exists()  # nothing was written to a default folder
