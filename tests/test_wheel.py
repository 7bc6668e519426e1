"""A built wheel carries the checkpoints and plans without environment variables, from another
folder, with no fallback (the full check in a fresh virtual environment is .ci/check-wheel)."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from tests.conftest import ROOT, SAMPLES


def test_pyproject_lists_every_package_of_the_source_tree():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.relative_to(ROOT).parent.parts) for p in (ROOT / "farmroute").rglob("__init__.py")}
    assert found | {"farmroute.models"} == listed


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    src = out / "src"  # a clean copy: no stale build/ of earlier builds goes into the wheel
    shutil.copytree(
        ROOT,
        src,
        ignore=shutil.ignore_patterns(
            ".git", ".venv", "runs", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache", ".hypothesis"
        ),
    )
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(src)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    [whl] = out.glob("farmroute-*.whl")
    return whl


def test_the_wheel_carries_the_checkpoints_and_their_cards(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        shipped = sorted(p.name for p in (ROOT / "models").iterdir() if p.suffix in (".pt", ".md", ".csv", ".png"))
        assert shipped and {f"farmroute/models/{n}" for n in shipped} <= names
        for n in shipped:
            assert z.read(f"farmroute/models/{n}") == (ROOT / "models" / n).read_bytes()
        modules = {n for n in names if n.endswith(".py")}
    source = {p.relative_to(ROOT).as_posix() for p in (ROOT / "farmroute").rglob("*.py")}
    assert source == modules


def test_the_installed_wheel_plans_from_another_folder_with_no_fallback(wheel, tmp_path):
    target = tmp_path / "site"
    r = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "FARMROUTE_MODELS"}
    env["PYTHONPATH"] = str(target)  # before the editable install of this checkout
    probe = subprocess.run(
        [
            sys.executable,
            "-c",
            "import farmroute, farmroute.solvers.jpds as j; print(farmroute.__file__); print(j.models_dir())",
        ],
        capture_output=True,
        text=True,
        cwd=work,
        env=env,
        timeout=120,
    )
    assert probe.returncode == 0, probe.stderr
    pkg, models = probe.stdout.split()
    assert Path(pkg).is_relative_to(target) and Path(models) == target / "farmroute" / "models"
    for objective, ckpt in (("distance", "jpds-distance.pt"), ("fuel", "jpds.pt")):
        out = work / f"plan-{objective}"
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "farmroute",
                "plan",
                str(SAMPLES / "dk_farm" / "fields.geojson"),
                str(SAMPLES / "dk_farm" / "fleet.yaml"),
                "--objective",
                objective,
                "--time-limit",
                "1",
                "--no-fallback",
                "--out",
                str(out),
            ],
            capture_output=True,
            text=True,
            cwd=work,
            env=env,
            timeout=300,
        )
        assert r.returncode == 0, r.stderr
        s = json.loads((out / "summary.json").read_text())
        assert s["fallback"] is None and s["planned_by"] == "auto" and "did not plan" not in r.stderr
        assert s["checkpoint"]["file"] == ckpt
        assert s["checkpoint"]["sha256"] == hashlib.sha256((ROOT / "models" / ckpt).read_bytes()).hexdigest()
