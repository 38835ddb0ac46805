"""Counter-based random numbers in pure torch integer ops (docs/design.md §3.2, seeds).

Every number is a pure function of ``(seed, *counters)``: the 64-bit seed and then each counter are
absorbed into a 32-bit state by a xor followed by the ``lowbias32`` integer finaliser (an avalanche
mix, so neighbouring counters give unrelated outputs). Nothing depends on the shape of the request, the
position of an element in it, or the device: scene ``k`` gets the same numbers whether it is sampled
alone or in a batch of 4096, on CPU or CUDA.

Values are carried in int64 tensors holding 32-bit unsigned integers. Products are formed from the
16-bit halves of the constant so that no intermediate exceeds 2**49: signed overflow is undefined
behaviour in C++, so we never rely on int64 multiplication wrapping around.

Counters are reduced modulo 2**32 (non-negative values below 2**32 are used as they are; scene ids,
slots, rounds and candidate indices are far below that). The seed is reduced modulo 2**64.
"""

from __future__ import annotations

import torch
from torch import Tensor

MASK32 = 0xFFFFFFFF
_MUL1 = 0x7FEB352D
_MUL2 = 0x846CA68B
# Initial state, non-zero so that seed 0 does not start at the finaliser's fixed point mix(0) = 0.
_INIT = 0x9E3779B9
_TO_UNIT = 2.0**-24

Counter = Tensor | int


def mix32_int(x: int) -> int:
    """The ``lowbias32`` finaliser on a Python int (taken modulo 2**32); returns an int in [0, 2**32)."""
    x &= MASK32
    x ^= x >> 16
    x = (x * _MUL1) & MASK32
    x ^= x >> 15
    x = (x * _MUL2) & MASK32
    x ^= x >> 16
    return x


def _mul32(x: Tensor, c: int) -> Tensor:
    """``(x * c) mod 2**32`` for int64 ``x`` in [0, 2**32) and ``c`` < 2**32, without int64 overflow:
    with ``c = c_hi * 2**16 + c_lo``, both partial products stay below 2**48."""
    return (x * (c & 0xFFFF) + (((x * (c >> 16)) & 0xFFFF) << 16)) & MASK32


def mix32(x: Tensor) -> Tensor:
    """The ``lowbias32`` finaliser elementwise on an int64 tensor of values in [0, 2**32); same shape."""
    x = x ^ (x >> 16)
    x = _mul32(x, _MUL1)
    x = x ^ (x >> 15)
    x = _mul32(x, _MUL2)
    return x ^ (x >> 16)


def _seed_state(seed: int) -> int:
    seed = int(seed) & 0xFFFFFFFFFFFFFFFF
    state = mix32_int(_INIT ^ (seed & MASK32))
    return mix32_int(state ^ (seed >> 32))


def random_bits(seed: int, *counters: Counter, device: torch.device | str | None = None) -> Tensor:
    """32 random bits per element as int64 in [0, 2**32), a pure function of ``(seed, *counters)``.

    ``counters`` are Python ints or integer tensors; tensors broadcast against each other and the result
    has their broadcast shape (a 0-d tensor on ``device`` when every counter is an int). Counter order
    matters. For speed, put the counters with the most elements last: each counter is absorbed at the
    broadcast shape of the counters up to it.
    """
    state: Tensor | int = _seed_state(seed)
    for c in counters:
        if isinstance(c, Tensor):
            if c.dtype.is_floating_point or c.dtype.is_complex or c.dtype == torch.bool:
                raise TypeError(f"counters must be integer tensors, got {c.dtype}")
            c = c.to(torch.int64) & MASK32
            state = mix32(c ^ state)
        elif isinstance(state, Tensor):
            state = mix32(state ^ (int(c) & MASK32))
        else:
            state = mix32_int(state ^ int(c))
    if isinstance(state, int):
        return torch.tensor(state, dtype=torch.int64, device=device)
    return state


def bits_to_uniform(bits: Tensor) -> Tensor:
    """Map 32-bit ints (int64 in [0, 2**32)) to float32 uniforms in [0, 1) from their top 24 bits (exact)."""
    return (bits >> 8).to(torch.float32) * _TO_UNIT


def uniform(seed: int, *counters: Counter, device: torch.device | str | None = None) -> Tensor:
    """float32 uniforms in [0, 1) (multiples of 2**-24), a pure function of ``(seed, *counters)``.

    Shape: the broadcast shape of the counter tensors (see :func:`random_bits`).
    """
    return bits_to_uniform(random_bits(seed, *counters, device=device))


def bits_to_int(bits: Tensor, low: int, high: int) -> Tensor:
    """Map 32-bit ints to integers in ``[low, high]`` (inclusive) by multiply-shift; int64, same shape."""
    span = int(high) - int(low) + 1
    if span < 1 or span > 2**31:
        raise ValueError(f"randint needs 1 <= high - low + 1 <= 2**31, got low={low}, high={high}")
    return int(low) + ((bits * span) >> 32)


def randint(
    seed: int, *counters: Counter, low: int, high: int, device: torch.device | str | None = None
) -> Tensor:
    """Integers uniform in ``[low, high]`` (inclusive), int64, a pure function of ``(seed, *counters)``."""
    return bits_to_int(random_bits(seed, *counters, device=device), low, high)
