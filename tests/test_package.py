"""The installed package: a wheel built from the repo, installed outside the checkout, runs on its own."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """The repo's wheel installed (without its dependencies, which this environment has) into a
    temporary target; returns the target and an environment that imports ebcadrl from there only."""
    root = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                    "-w", str(root / "dist"), str(REPO)], check=True, capture_output=True, timeout=300)
    (wheel,) = (root / "dist").glob("ebcadrl-*.whl")
    target = root / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target),
                    str(wheel)], check=True, capture_output=True, timeout=300)
    env = {**os.environ, "PYTHONPATH": str(target), "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    return target, env


def test_the_wheel_holds_the_configs_the_kernel_sources_and_the_console_scripts(installed):
    target, _ = installed
    (wheel,) = (target.parent / "dist").glob("ebcadrl-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "ebcadrl/conf/config.yaml" in names and "ebcadrl/conf/experiment/eb_cadrl.yaml" in names
    assert "ebcadrl/conf/recipe/fast.yaml" in names and "ebcadrl/py.typed" in names
    assert "ebcadrl/models/kernels/sarl_amx.c" in names and "ebcadrl/sim/orca_c.c" in names
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    scripts = zipfile.ZipFile(wheel).read(entry_points).decode()
    for name in ("train", "evaluate", "render", "report", "bench", "dashboard"):  # a module or a package's
        assert re.search(rf"^ebcadrl-{name} = ebcadrl\.{name}[.:]", scripts, re.MULTILINE), scripts


def test_the_installed_package_trains_outside_the_checkout(installed, tmp_path):
    target, env = installed
    where = subprocess.run([sys.executable, "-c", "import ebcadrl; print(ebcadrl.__file__)"], cwd=tmp_path,
                           env=env, capture_output=True, text=True, check=True)
    assert Path(where.stdout.strip()).is_relative_to(target)  # not the checkout's src/
    script = target / "bin" / "ebcadrl-train"  # the console script pip wrote
    printed = subprocess.run([str(script), "--cfg", "job", "+experiment=eb_cadrl"],
                             cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert printed.returncode == 0, printed.stderr[-2000:]
    assert "entity_type: true" in printed.stdout
    run = subprocess.run([sys.executable, "-m", "ebcadrl.train", "+experiment=smoke", "logger=none",
                          f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert (tmp_path / "run" / "eval" / "test" / "metrics.json").is_file()
