"""The robot's discrete action set (docs/design.md §3.4)."""

from __future__ import annotations

import math

import torch


def holonomic_speed_fractions(num_speeds: int = 5) -> list[float]:
    """Speeds as fractions of v_pref, slowest first: ``(e^((j+1)/n) − 1)/(e − 1)``, j < n = num_speeds."""
    return [(math.exp((j + 1) / num_speeds) - 1.0) / (math.e - 1.0) for j in range(num_speeds)]


def holonomic_actions(
    v_pref: torch.Tensor | float,
    num_speeds: int = 5,
    num_headings: int = 16,
    *,
    dtype: torch.dtype | None = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Holonomic velocity set ``[..., 1 + num_speeds·num_headings, 2]`` (vx, vy in m/s, world frame).

    Index 0 is stop; index ``1 + num_speeds·k + j`` is speed ``s_j`` (``holonomic_speed_fractions`` ·
    v_pref) along heading ``2πk/num_headings``. ``v_pref``: a float (→ ``[A, 2]``) or a tensor ``[...]``
    of per-env preferred speeds (→ ``[..., A, 2]``). dtype/device default to the tensor's (float32/CPU
    for a float).
    """
    if num_speeds < 1 or num_headings < 1:
        raise ValueError(f"num_speeds and num_headings must be >= 1, got {num_speeds}, {num_headings}")
    if isinstance(v_pref, torch.Tensor):
        dtype = dtype or (v_pref.dtype if v_pref.is_floating_point() else torch.float32)
        device = device or v_pref.device
    else:
        dtype = dtype or torch.float32
    v_pref = torch.as_tensor(v_pref, dtype=dtype, device=device)
    # Unit-speed directions in float64 so that cos/sin round once to the target dtype.
    fractions = torch.tensor(holonomic_speed_fractions(num_speeds), dtype=torch.float64)
    angles = torch.arange(num_headings, dtype=torch.float64) * (2.0 * math.pi / num_headings)
    unit = torch.stack([torch.cos(angles), torch.sin(angles)], dim=-1)  # [K, 2]
    moves = (unit[:, None, :] * fractions[None, :, None]).reshape(num_headings * num_speeds, 2)
    table = torch.cat([torch.zeros(1, 2, dtype=torch.float64), moves]).to(dtype=dtype, device=device)
    return table * v_pref[..., None, None]
