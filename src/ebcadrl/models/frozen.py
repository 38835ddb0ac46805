"""A value network with fixed weights, compiled for inference (evaluation and benchmarks only).

``torch.compile`` with Inductor's *freezing* folds the weights into the compiled graph as constants:
on the CPU it pre-packs them for oneDNN and fuses bias and ReLU into the matrix products, which is
what bfloat16 needs to come near its matmul roof (eager bfloat16 spends most of its time outside the
products). Because the weights are baked in, the compiled copy never sees later updates: build it only
where the weights no longer change (``ebcadrl.evaluate``, ``ebcadrl.bench``), never inside training.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

__all__ = ["FrozenValueNetwork"]

_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16}


class FrozenValueNetwork(nn.Module):
    """``forward(features [..., N, F], present [..., N]) → value [..., 1]`` (float32) of a frozen,
    compiled copy of ``network`` whose weights are cast to ``precision`` (``float32``/``bfloat16``).

    Inputs are cast to that precision; the value comes back as float32. The first call for each input
    shape compiles (tens of seconds on a CPU); later calls of that shape reuse it. Call it under
    ``torch.no_grad()`` or ``torch.inference_mode()`` (the lookahead does): freezing needs no autograd.
    Attributes the lookahead reads from value networks (``entity_type``) are forwarded.
    """

    def __init__(self, network: nn.Module, precision: str = "float32") -> None:
        super().__init__()
        if precision not in _DTYPES:
            raise ValueError(f"precision must be one of {sorted(_DTYPES)}, got {precision!r}")
        self.precision = precision
        self.dtype = _DTYPES[precision]
        self.entity_type = getattr(network, "entity_type", True)
        frozen = copy.deepcopy(network).to(self.dtype).eval()
        for p in frozen.parameters():
            p.requires_grad_(False)
        self.network = frozen
        self._compiled = torch.compile(frozen, dynamic=False, options={"freezing": True})

    def forward(self, features: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
        if torch.is_grad_enabled():
            raise RuntimeError("FrozenValueNetwork is for inference: call it under torch.no_grad()")
        return self._compiled(features.to(self.dtype), present).float()
