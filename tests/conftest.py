"""Shared test fixtures: one torch thread, the reference data in ``data/reference/``, the AMX kernel."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

import ebcadrl.sim.orca as orca_mod
from ebcadrl.models.kernels.sarl_amx import amx_unavailable
from ebcadrl.sim.orca_c import c_kernel_unavailable

torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO / "data" / "reference"  # provenance and licences: data/reference/README.md
ORCA_REFERENCE = REFERENCE / "orca"
EBCADRL_REFERENCE = REFERENCE / "ebcadrl"


@pytest.fixture(scope="session")
def orca_reference() -> Path:
    """``data/reference/orca``: RVO2 trajectories."""
    return ORCA_REFERENCE


@pytest.fixture(scope="session")
def ebcadrl_reference() -> Path:
    """``data/reference/ebcadrl``: the authors' features, values and checkpoints."""
    return EBCADRL_REFERENCE


@pytest.fixture(scope="session")
def amx_kernel() -> None:
    """Skips, with the reason, where the fused AMX kernel cannot run (``amx_unavailable``)."""
    reason = amx_unavailable()
    if reason is not None:
        pytest.skip(f"the AMX kernel cannot run here: {reason}")


@pytest.fixture(scope="session")
def reward_sweep(tmp_path_factory, wandb_local_dirs) -> tuple[Path, str]:
    """A real 2 × 2 multirun (basic launcher) of the smoke run over two collision weights, logged to
    offline W&B without model artifacts (``logger.log_model=false``, as for big sweeps): (sweep dir, its
    output). Shared by the sweep, W&B and dashboard tests."""
    from test_sweeps import multirun

    sweep = tmp_path_factory.mktemp("reward") / "sweep"
    return sweep, multirun(sweep, "logger.log_model=false",
                           sweep=("reward.collision.child=-1,-4", "reward.collision.bicycle=-1,-2"))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``make test`` runs two workers, ``--dist loadgroup``) the tests of the shared
    ``reward_sweep`` share one worker, so that its multirun runs once, not once per worker."""
    for item in items:
        if "reward_sweep" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("reward_sweep"))


@pytest.fixture(scope="session", autouse=True)
def wandb_local_dirs(tmp_path_factory) -> None:
    """W&B's staging (tables, model artifacts) and cache in a temporary folder, never the home folder;
    subprocesses inherit it through the environment."""
    root = tmp_path_factory.mktemp("wandb")
    dirs = (("WANDB_DATA_DIR", "data"), ("WANDB_CACHE_DIR", "cache"), ("WANDB_CONFIG_DIR", "config"))
    for var, sub in dirs:
        os.environ.setdefault(var, str(root / sub))


# ORCA's solver has four code paths that must give the same bits: the C loop (``orca_c``, what the CPU
# runs by default), LP1 solved up front for all rows ("dense", small problems), LP1 solved lazily on
# gathered rows ("lazy", large problems on the CPU) and the sync-free masked path used on accelerators
# ("device").
ORCA_MODES = ["c", "dense", "lazy", "device"]


@pytest.fixture(params=ORCA_MODES)
def mode(request, monkeypatch):
    """Runs a test once per ORCA code path (``ORCA_MODES``)."""
    if request.param == "c":
        why = c_kernel_unavailable()
        if why is not None:
            pytest.skip(f"the C ORCA step cannot run here: {why}")
    else:
        monkeypatch.setattr(orca_mod, "_AUTO_C", False)
    if request.param == "dense":
        monkeypatch.setattr(orca_mod, "_LAZY_MIN", 1 << 60)
    elif request.param == "lazy":
        monkeypatch.setattr(orca_mod, "_LAZY_MIN", 0)
    elif request.param == "device":
        monkeypatch.setattr(orca_mod, "_HOST_DEVICES", ())
    return request.param
