"""ORCA's step on the CPU as one scalar C loop (``orca_c.c``): the same bits as ``orca.py``, faster.

``orca.py``'s torch and NumPy steps work on whole batches of small arrays, where every call costs
more than its arithmetic; ``orca_c.c`` runs RVO2's algorithm agent by agent, in the same float32
operations (docs/performance.md has the figures against RVO2 itself). It covers the step without
polygon obstacles; ``orca_velocities(kernel="auto")`` uses it on the CPU wherever it applies. The C
file is compiled on first use and cached (``ebcadrl.native``) and loaded with ``ctypes``.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import torch
from torch import Tensor

from ebcadrl.native import build_library

__all__ = ["c_kernel_unavailable", "orca_step_c"]

_SOURCE = Path(__file__).with_name("orca_c.c")
# -ffp-contract=off: no fused multiply-adds, so that every product is rounded as RVO2 rounds it;
# -fno-math-errno: sqrtf is the instruction (errno is never read); no -march: a library in a shared
# cache must run on every CPU that finds it there.
_FLAGS = ["-O3", "-ffp-contract=off", "-fno-fast-math", "-fno-math-errno", "-fPIC", "-shared"]


@functools.cache
def _library() -> ctypes.CDLL:
    lib = ctypes.CDLL(str(build_library(_SOURCE, _FLAGS)))
    lib.ebc_orca_step.restype = ctypes.c_int
    # M, N, K; p, v, pref, radius, vmax, inv_dt, inv_tau, nd2, present, is_static; full; out
    pointer = ctypes.c_void_p
    lib.ebc_orca_step.argtypes = [ctypes.c_int64] * 3 + [pointer] * 10 + [ctypes.c_int, pointer]
    return lib


@functools.cache
def c_kernel_unavailable() -> str | None:
    """Why the C step cannot run here (a phrase), or None when it can: a C compiler, and the kernel
    built and loaded (the first call builds it, once per cache)."""
    try:
        _library()
    except (OSError, RuntimeError) as err:
        return str(err)
    return None


def _per_agent(t: Tensor, M: int, N: int) -> Tensor:
    return t.expand(M, N).contiguous()


def orca_step_c(position: Tensor, velocity: Tensor, pref_velocity: Tensor, radius: Tensor, max_speed: Tensor,
                dt: Tensor, tau: Tensor, nd: Tensor, static: Tensor | None, present: Tensor | None, K: int,
                full: bool) -> Tensor:
    """``orca_velocities`` without obstacles, through ``orca_c.c``: CPU float32 ``position``,
    ``velocity``, ``pref_velocity`` ``[M, N, 2]`` (m, m/s), ``radius`` (m), ``max_speed`` (m/s) ``[M, N]``;
    ``dt``, ``tau``, ``nd`` (s, s, m) 0-dim or ``[M, N]``; ``static``/``present`` bool ``[M, N]`` or None;
    ``K`` lines per agent, ``full`` the static responsibility. Returns the new velocities ``[M, N, 2]``."""
    M, N = radius.shape
    inv_dt, inv_tau = _per_agent(dt.reciprocal(), M, N), _per_agent(tau.reciprocal(), M, N)
    nd2 = _per_agent((nd * nd).clamp_max(torch.finfo(torch.float32).max), M, N)
    tensors = [t.contiguous() for t in (position, velocity, pref_velocity, radius, max_speed)]
    masks = [None if t is None else t.contiguous().view(torch.uint8) for t in (present, static)]
    out = torch.empty(M, N, 2, dtype=torch.float32)
    ptrs = [None if t is None else t.data_ptr() for t in (*tensors, inv_dt, inv_tau, nd2, *masks)]
    if _library().ebc_orca_step(M, N, K, *ptrs, int(full), out.data_ptr()) != 0:
        raise MemoryError(f"orca_c: no memory for the workspace of {N} agents and {K} lines")
    return out
