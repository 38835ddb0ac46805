"""Value networks compiled for acting: chunked ``torch.compile`` graphs, under ``torch.no_grad()``.

Both classes run the network on fixed-size chunks of joint states, so that one compiled graph (plus
one for the last, shorter chunk) serves every batch size.

* ``FrozenValueNetwork`` (evaluation and benchmarks): a copy whose weights are cast to the precision
  and, in bfloat16, compiled with Inductor's *freezing*: the weights become constants of the graph,
  pre-packed for oneDNN with bias and ReLU fused into the matrix products, which is what bfloat16
  needs to come near its matmul roof. In float32 freezing gains nothing measurable (oneDNN's packed
  float32 products are no faster than plain ones here), and a graph with frozen weights is never
  cached on disk, so float32 compiles without it. bfloat16 graphs also get a C++ wrapper (Inductor's
  ``cpp_wrapper``) instead of a Python one. A SARL / EB-CADRL network in bfloat16 on a CPU with AMX
  runs instead through one fused C kernel (``kernel="amx"``, ``models.kernels.sarl_amx``), which
  puts the elementwise work that caps Inductor's graph inside the products' epilogues. The frozen
  copy never sees later updates: build it where the weights no longer change (``ebcadrl.evaluate``,
  ``ebcadrl.bench``), or, through the AMX kernel, retake them with ``refreeze`` (training's
  acting after every round of updates, its validation and test).
* ``CompiledValueNetwork`` (training's acting and validation where the AMX kernel cannot run):
  the live network, its weights inputs of the graph (never frozen), so every SGD step or loaded
  checkpoint is seen by the next call; in bfloat16 the autocast runs inside the graph.
"""

from __future__ import annotations

import contextlib
import copy

import torch
from torch import nn
from torch._dynamo import config as dynamo_config
from torch._inductor import config as inductor_config

from ebcadrl.models.features import flatten_rows, state_chunks
from ebcadrl.models.kernels.sarl_amx import AmxSarl, amx_unavailable, unsupported_network

__all__ = ["FROZEN_KERNELS", "CompiledValueNetwork", "FrozenValueNetwork", "frozen_kernel"]

# How a frozen network runs: "inductor" (torch.compile), "amx" (the fused kernel, bfloat16 SARL on a
# CPU with AMX) or "auto" (amx where it can run, inductor elsewhere).
FROZEN_KERNELS = ("auto", "inductor", "amx")

_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16}
# All instances of one class compile the same code, so they share dynamo's limit on graphs per code
# object (8 by default): two precisions at three batch sizes already need 12.
_GRAPHS_PER_PROCESS = 64


class _CastInputs(nn.Module):
    """``network(features.to(dtype), present)``: the cast inside the compiled graph, fused into the
    network's first kernel."""

    def __init__(self, network: nn.Module, dtype: torch.dtype) -> None:
        super().__init__()
        self.network, self.dtype = network, dtype

    def forward(self, features: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
        return self.network(features.to(self.dtype), present)


class _Autocast(nn.Module):
    """``network(features, present)`` under bfloat16 autocast (``enabled``): the live network's
    weights stay float32 and are cast inside the compiled graph."""

    def __init__(self, network: nn.Module, enabled: bool) -> None:
        super().__init__()
        self.network, self.enabled = network, enabled

    def forward(self, features: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
        with torch.autocast(features.device.type, dtype=torch.bfloat16, enabled=self.enabled):
            return self.network(features, present)


class _ChunkedCompiled(nn.Module):
    """``forward(features [..., N, F], present [..., N]) → value [..., 1]`` (float32) through
    ``self._compiled`` on chunks of ``chunk_rows // N`` joint states, under ``_compile_settings``."""

    def __init__(self, precision: str, chunk_rows: int, entity_type: bool) -> None:
        super().__init__()
        if precision not in _DTYPES:
            raise ValueError(f"precision must be one of {sorted(_DTYPES)}, got {precision!r}")
        if int(chunk_rows) < 1:
            raise ValueError(f"chunk_rows must be a positive int, got {chunk_rows!r}")
        self.precision = precision
        self.dtype = _DTYPES[precision]
        self.chunk_rows = int(chunk_rows)
        self.entity_type = entity_type
        self._compiled: nn.Module | None = None

    def _compile_settings(self) -> contextlib.ExitStack:
        stack = contextlib.ExitStack()
        stack.enter_context(dynamo_config.patch(recompile_limit=_GRAPHS_PER_PROCESS))
        return stack

    def forward(self, features: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
        if torch.is_grad_enabled():
            raise RuntimeError(f"{type(self).__name__} is for inference: call it under torch.no_grad()")
        *lead, n, f = features.shape
        x, mask = features.reshape(-1, n, f), present.reshape(-1, n)
        if x.shape[0] == 0:
            return features.new_zeros(*lead, 1, dtype=torch.float32)
        with self._compile_settings():
            values = [self._compiled(x[c], mask[c]) for c in state_chunks(x.shape[0], self.chunk_rows, n)]
        return torch.cat(values).reshape(*lead, 1).float()


class CompiledValueNetwork(_ChunkedCompiled):
    """``forward(features [..., N, F], present [..., N]) → value [..., 1]`` (float32) of ``network``
    itself (not a copy), compiled, in ``precision`` (bfloat16: autocast inside the graph).

    The weights are graph inputs, so updates to ``network`` (SGD steps, ``load_state_dict``) reach the
    next call without a recompilation; never compile it with Inductor's freezing, which would bake in
    the weights of the first call. Each new chunk shape compiles once, as for
    ``FrozenValueNetwork``. Call it under ``torch.no_grad()`` or ``torch.inference_mode()``.
    """

    def __init__(self, network: nn.Module, precision: str = "float32", chunk_rows: int = 4096) -> None:
        super().__init__(precision, chunk_rows, getattr(network, "entity_type", True))
        self.network = network
        self._compiled = torch.compile(_Autocast(network, self.dtype == torch.bfloat16), dynamic=False)


def frozen_kernel(network: nn.Module, precision: str, kernel: str = "auto") -> str:
    """The kernel (``"inductor"`` or ``"amx"``) that ``FrozenValueNetwork(network, precision,
    kernel)`` runs: ``auto`` takes ``amx`` for a SARL / EB-CADRL network in bfloat16 on a CPU with AMX.
    Raises ``ValueError`` for an unknown ``kernel`` and, for ``kernel="amx"``, where it cannot run."""
    if kernel not in FROZEN_KERNELS:
        raise ValueError(f"kernel must be one of {list(FROZEN_KERNELS)}, got {kernel!r}")
    if kernel == "inductor":
        return kernel
    wrong_precision = None if precision == "bfloat16" else f"precision is {precision!r}, not 'bfloat16'"
    reasons = [why for why in (wrong_precision, unsupported_network(network)) if why]
    if not reasons and (why := amx_unavailable()):  # builds the kernel: asked only when it would run
        reasons.append(why)
    if kernel == "amx" and reasons:
        raise ValueError(f"kernel='amx' cannot run: {'; '.join(reasons)}")
    return "inductor" if reasons else "amx"


class FrozenValueNetwork(_ChunkedCompiled):
    """``forward(features [..., N, F], present [..., N]) → value [..., 1]`` (float32) of a frozen,
    compiled copy of ``network`` whose weights are cast to ``precision`` (``float32``/``bfloat16``).

    ``kernel`` (``frozen_kernel``): ``inductor`` flattens the input to ``[E, N, F]`` and runs it
    through ``torch.compile`` in chunks of ``chunk_rows // N`` joint states, the last chunk shorter
    (``network`` must value each joint state on its own; every value network here does). Each new
    chunk shape compiles once (seconds on a CPU): a lookahead over B envs needs two, and the full
    chunk is shared by every B. ``amx`` packs the weights for the fused kernel (``AmxSarl``), which
    compiles nothing per shape. Call it under ``torch.no_grad()`` or ``torch.inference_mode()`` (the
    lookahead does). Attributes the lookahead reads from value networks (``entity_type``) are
    forwarded.
    """

    def __init__(self, network: nn.Module, precision: str = "float32", chunk_rows: int = 4096,
                 kernel: str = "auto") -> None:
        super().__init__(precision, chunk_rows, getattr(network, "entity_type", True))
        self.kernel = frozen_kernel(network, precision, kernel)
        frozen = copy.deepcopy(network).to(self.dtype).eval()
        for p in frozen.parameters():
            p.requires_grad_(False)
        self.network = frozen
        self._amx = AmxSarl(frozen) if self.kernel == "amx" else None
        if self._amx is None:
            self._compiled = torch.compile(_CastInputs(frozen, self.dtype), dynamic=False)

    def refreeze(self, network: nn.Module) -> None:
        """Take ``network``'s current weights (same architecture): the AMX kernel repacks them, cheap
        against a round of updates (docs/performance.md). An Inductor copy has its weights compiled into
        its graphs; build a new ``FrozenValueNetwork`` instead (``RuntimeError``)."""
        if self._amx is None:
            raise RuntimeError("refreeze needs kernel='amx': an Inductor graph has its weights compiled in")
        with torch.no_grad():
            self.network.load_state_dict(network.state_dict())
        self._amx = AmxSarl(self.network)

    def forward(self, features: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
        if self._amx is None:
            return super().forward(features, present)
        if torch.is_grad_enabled():
            raise RuntimeError(f"{type(self).__name__} is for inference: call it under torch.no_grad()")
        x, mask, lead = flatten_rows(features, present, self.network.input_dim, type(self).__name__)
        return self._amx(x, mask).reshape(*lead, 1)

    def _compile_settings(self) -> contextlib.ExitStack:
        stack = super()._compile_settings()
        if self.dtype == torch.bfloat16:
            # Inductor reads `freezing` from its global config when a graph is compiled (on a call with
            # a new shape); `torch.compile(options={"freezing": True})` does not reach that check (torch
            # 2.13), so the weights would stay graph inputs and nothing would be packed or fused.
            stack.enter_context(inductor_config.patch(freezing=True))
            # The graph's wrapper in C++ rather than Python: a chunk runs a few tens of kernels, and
            # their calls from Python cost a measurable share of a bfloat16 chunk (float32 chunks are
            # slow enough not to notice). Each new shape compiles a little longer.
            stack.enter_context(inductor_config.patch(cpp_wrapper=True))
        return stack
