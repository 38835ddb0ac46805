"""What this machine computes well and how this process uses it: the CPU's name and flags, the
precision ``auto`` picks, the device, the threads and the allocator's thresholds.

bfloat16 pays only where the hardware computes it natively: on a CPU with AMX or AVX512-BF16, or a
CUDA device that supports it. Elsewhere PyTorch emulates it, many times slower than float32, so
``precision: auto`` (``policy.precision``, ``algo.precision``) takes float32 there.

The batched simulator allocates and frees many mid-sized temporaries per step. glibc's default
thresholds hand such blocks back to the kernel (``munmap``/trim) and fault them in again on the next
step (docs/performance.md counts the page faults). ``tune_allocator`` raises the mmap and
trim thresholds to keep them in the heap (as ``MALLOC_MMAP_THRESHOLD_``/``MALLOC_TRIM_THRESHOLD_`` do).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os
import platform
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch

PRECISIONS = ("auto", "float32", "bfloat16")
NATIVE_BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD = 32 * 1024 * 1024  # glibc's maximum on 64-bit
_TRIM_THRESHOLD = 1024 * 1024 * 1024


@functools.cache
def cpu_flags() -> frozenset[str]:
    """The CPU's feature flags (``/proc/cpuinfo``'s ``flags``); empty where the OS does not say."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return frozenset(line.split(":", 1)[1].split())
    except OSError:
        pass
    return frozenset()


@functools.cache
def cpu_model() -> str:
    """The CPU's model name (as ``lscpu`` prints it), else ``platform.processor()``."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def bfloat16_unsupported(device: torch.device) -> str | None:
    """Why ``device`` does not compute bfloat16 natively (a phrase), or None when it does."""
    if device.type == "cuda":
        if not torch.cuda.is_available():
            return "CUDA is not available"
        name = torch.cuda.get_device_name(device)
        return None if torch.cuda.is_bf16_supported() else f"{name} lacks bfloat16"
    if device.type != "cpu":
        return f"bfloat16 on {device.type} is not known to pay"
    flags = cpu_flags()
    if not flags:
        return "the CPU's flags cannot be read"
    if not any(f in flags for f in NATIVE_BF16_CPU_FLAGS):
        return f"{cpu_model()} has neither AMX nor AVX512-BF16 (bfloat16 is emulated)"
    return None


@dataclass(frozen=True)
class PrecisionChoice:
    """One ``*.precision`` key: what was asked, what runs, and why."""

    key: str
    requested: str
    chosen: str
    reason: str


def choose_precision(key: str, requested: str, device: torch.device) -> PrecisionChoice:
    """``requested`` (``auto``, ``float32`` or ``bfloat16``) for config key ``key`` on ``device``.

    ``auto`` takes bfloat16 where ``device`` computes it natively and float32 elsewhere. An explicit
    ``bfloat16`` where it is emulated runs as asked, with one warning that gives the measured cost."""
    if requested not in PRECISIONS:
        raise ValueError(f"{key} must be one of {list(PRECISIONS)}, got {requested!r}")
    why_not = bfloat16_unsupported(device)
    if requested == "auto":
        chosen = "float32" if why_not else "bfloat16"
        reason = f"auto: {why_not}" if why_not else f"auto: {_native_reason(device)}"
        return PrecisionChoice(key, requested, chosen, reason)
    if requested == "bfloat16" and why_not:
        warn_emulated_bfloat16(key, why_not)
        return PrecisionChoice(key, requested, requested, f"as set; {why_not}")
    return PrecisionChoice(key, requested, requested, "as set")


def _native_reason(device: torch.device) -> str:
    if device.type == "cuda":
        return f"{torch.cuda.get_device_name(device)} computes bfloat16"
    native = [f for f in NATIVE_BF16_CPU_FLAGS if f in cpu_flags()]
    return f"{cpu_model()} computes bfloat16 natively ({', '.join(native)})"


@functools.cache
def warn_emulated_bfloat16(key: str, why_not: str) -> None:
    """Warn once per key that bfloat16 is emulated here, with a matmul timed in both precisions."""
    ratio = emulated_slowdown()
    warnings.warn(f"{key}=bfloat16, but {why_not}: a 256x256 matmul ran {ratio:.1f}x slower than in float32 "
                  f"here; set {key}=auto (or float32)", stacklevel=3)


@functools.cache
def emulated_slowdown(n: int = 256, repeats: int = 5) -> float:
    """Time of an ``n × n`` CPU matmul in bfloat16 over float32 (best of ``repeats``), measured once."""
    times = {}
    for dtype in (torch.float32, torch.bfloat16):
        a = torch.randn(n, n).to(dtype)
        torch.mm(a, a)
        best = float("inf")
        for _ in range(repeats):
            start = time.perf_counter()
            torch.mm(a, a)
            best = min(best, time.perf_counter() - start)
        times[dtype] = best
    return times[torch.bfloat16] / times[torch.float32]


# ------------------------------------------------------------------------------ device, threads, allocator
def resolve_device(name: str, key: str = "trainer.device") -> torch.device:
    """The device ``name`` (``auto``: CUDA when present, else the CPU); a device this machine lacks is a
    ``ValueError`` naming ``key`` (the config key or option that gave ``name``)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise ValueError(f"{key} must be auto, cpu, cuda or cuda:N, got {name!r}") from None
    if device.type not in ("cpu", "cuda"):
        raise ValueError(f"{key} must be auto, cpu, cuda or cuda:N, got {name!r}")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"{key}={name!r} but CUDA is not available here: use {key}=auto or cpu")
    count = torch.cuda.device_count() if device.type == "cuda" else 0
    if device.type == "cuda" and device.index is not None and device.index >= count:
        raise ValueError(f"{key}={name!r} but this machine has {count} CUDA devices")
    return device


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def configure_torch(threads: int, seed: int) -> None:
    """Threads, seed (``trainer.threads``, ``seed``) and allocator thresholds for this process.

    More threads than usable cores only makes them wait for each other, so that is warned about."""
    if threads < 1:
        raise ValueError(f"trainer.threads must be >= 1, got {threads}")
    cores = usable_cores()
    if threads > cores:
        warnings.warn(f"trainer.threads={threads} exceeds the {cores} CPU cores this process may use: "
                      "the threads will contend for them and run slower than one per core", stacklevel=2)
    tune_allocator()
    torch.set_num_threads(threads)
    torch.manual_seed(seed)


def tune_allocator() -> bool:
    """Raise glibc's mmap/trim thresholds for this process (module docstring); returns whether it
    applied (False on non-glibc platforms, or when ``EBCADRL_NO_MALLOPT`` is set)."""
    if os.environ.get("EBCADRL_NO_MALLOPT"):
        return False
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    ok = mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD) == 1
    return bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD) == 1 and ok)
