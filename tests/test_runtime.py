"""``precision: auto``: bfloat16 only where the hardware computes it natively, and the choice recorded."""

from __future__ import annotations

import warnings

import pytest
import torch

from ebcadrl import runtime
from ebcadrl.config import Config
from ebcadrl.runtime import choose_precision
from ebcadrl.training.builders import resolve_precisions

CPU = torch.device("cpu")
ZEN3_FLAGS = frozenset({"avx2", "fma", "sse4_2"})  # an AMD EPYC (Zen 3): no AVX-512, no AMX
SAPPHIRE_FLAGS = frozenset({"avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16"})


@pytest.fixture
def cpu_with(monkeypatch):
    def set_flags(flags: frozenset[str]) -> None:
        monkeypatch.setattr(runtime, "cpu_flags", lambda: flags)
    return set_flags


def test_auto_takes_float32_where_bfloat16_is_emulated(cpu_with):
    cpu_with(ZEN3_FLAGS)
    choice = choose_precision("policy.precision", "auto", CPU)
    assert choice.chosen == "float32"
    assert "neither AMX nor AVX512-BF16" in choice.reason


@pytest.mark.parametrize("flags", [SAPPHIRE_FLAGS, frozenset({"avx512f", "avx512_bf16"})])
def test_auto_takes_bfloat16_where_the_cpu_computes_it(cpu_with, flags):
    cpu_with(flags)
    choice = choose_precision("algo.precision", "auto", CPU)
    assert choice.chosen == "bfloat16"
    assert "natively" in choice.reason


def test_unreadable_cpu_flags_fall_back_to_float32(cpu_with):
    cpu_with(frozenset())
    assert choose_precision("policy.precision", "auto", CPU).chosen == "float32"


def test_explicit_bfloat16_where_emulated_runs_but_warns_once_with_the_measured_cost(cpu_with):
    cpu_with(ZEN3_FLAGS)
    runtime.warn_emulated_bfloat16.cache_clear()
    with pytest.warns(UserWarning, match=r"policy\.precision=bfloat16.*slower than in float32"):
        assert choose_precision("policy.precision", "bfloat16", CPU).chosen == "bfloat16"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        choose_precision("policy.precision", "bfloat16", CPU)  # once per key: no second warning
    assert runtime.emulated_slowdown() > 0


def test_explicit_float32_is_kept(cpu_with):
    cpu_with(SAPPHIRE_FLAGS)
    assert choose_precision("algo.precision", "float32", CPU).chosen == "float32"


def test_unknown_precision_names_the_key():
    with pytest.raises(ValueError, match="algo.precision"):
        choose_precision("algo.precision", "float16", CPU)


def test_resolve_precisions_replaces_auto_in_the_config(cpu_with):
    cpu_with(ZEN3_FLAGS)
    cfg = Config()
    assert cfg.policy.precision == cfg.algo.precision == "auto"
    choices = resolve_precisions(cfg, CPU)
    assert cfg.policy.precision == cfg.algo.precision == "float32"
    assert choices["policy.precision"]["requested"] == "auto"
    assert choices["algo.precision"]["chosen"] == "float32"


def test_the_lookahead_refuses_an_unresolved_auto():
    from ebcadrl.policy.lookahead import OneStepLookahead
    with pytest.raises(ValueError, match="auto"):
        OneStepLookahead(torch.nn.Identity(), None, torch.zeros(81, 2), time_step=0.25, discount=0.9,
                         precision="auto")
