"""The SARL / EB-CADRL network's frozen bfloat16 inference as one fused C kernel on Intel AMX.

``sarl_amx.c`` runs the whole network per block of joint states, with every bias, ReLU, the g_m
term, the attention score head and the attention-weighted sum inside the matrix products'
epilogues. That is what brings the bfloat16 lookahead to its ``torch.mm`` roof, where Inductor's
graph stays well below it (docs/performance.md has the shares, docs/compilation.md the design),
because PyTorch's oneDNN bindings fuse no broadcast add into a product and the passes between
products are bound by memory bandwidth.

The C file is compiled on first use and cached (``ebcadrl.native``) and loaded with ``ctypes``.
``amx_unavailable()`` says why it cannot be used on this machine (not Linux x86-64, no AMX, no
compiler, a failed build, an OS that refuses the AMX tile state), or None.
"""

from __future__ import annotations

import ctypes
import functools
import platform
from pathlib import Path

import torch
from torch import nn

from ebcadrl.models.features import ROBOT_FEATURES
from ebcadrl.models.sarl import SARL
from ebcadrl.native import build_library, compiler

__all__ = ["AmxSarl", "amx_unavailable", "pack_vnni", "unsupported_network"]

_SOURCE = Path(__file__).with_name("sarl_amx.c")
_FLAGS = ["-O3", "-fPIC", "-shared", "-fopenmp", "-mavx512f", "-mavx512bw", "-mavx512vl", "-mavx512dq",
          "-mavx512bf16", "-mamx-tile", "-mamx-bf16", "-mfma"]
_CPU_FLAGS = ("amx_tile", "amx_bf16", "avx512_bf16", "avx512bw", "avx512vl")
# Joint states per block: 16 × 27 entity rows (432, a whole number of 16-row tiles) keep a block's
# intermediates (~1 MB) in a 2 MB L2.
_BLOCK_ROWS = 432


def _hardware_unavailable() -> str | None:
    if platform.system() != "Linux" or platform.machine() != "x86_64":
        return f"needs Linux on x86-64, this is {platform.system()} on {platform.machine()}"
    try:
        flags = next(
            (line.split(":", 1)[1].split() for line in Path("/proc/cpuinfo").read_text().splitlines()
             if line.startswith("flags")), [])
    except OSError as err:
        return f"cannot read /proc/cpuinfo ({err})"
    missing = [f for f in _CPU_FLAGS if f not in flags]
    if missing:
        return f"the CPU lacks {', '.join(missing)}"
    if compiler() is None:
        return "no C compiler found ($CC, cc or gcc)"
    return None


@functools.cache
def amx_unavailable() -> str | None:
    """Why the AMX kernel cannot run here (a sentence), or None when it can: Linux on x86-64, a CPU
    with AMX and AVX-512 bfloat16, a C compiler, and then the kernel built, loaded and granted the
    AMX tile state by the OS (Linux ≥ 5.16). The first call that gets that far builds the kernel
    (once per cache)."""
    reason = _hardware_unavailable()
    if reason is not None:
        return reason
    try:
        _library()
    except (OSError, RuntimeError) as err:
        return str(err)
    return None


def unsupported_network(network: nn.Module) -> str | None:
    """Why ``AmxSarl`` cannot run ``network`` (a sentence), or None: it runs SARL / EB-CADRL networks
    on the CPU whose f_v has at least one hidden layer."""
    if not isinstance(network, SARL):
        return f"{type(network).__name__} is not a SARL network"
    if len(network.mlp3) < 2:
        return "the kernel needs at least one hidden layer in f_v (model mlp3)"
    if any(p.device.type != "cpu" for p in network.parameters()):
        return "the network is not on the CPU"
    return None


@functools.cache
def _library() -> ctypes.CDLL:
    """The compiled kernel, loaded, with the process's permission to use AMX tiles requested."""
    reason = _hardware_unavailable()
    if reason is not None:
        raise RuntimeError(f"the AMX SARL kernel cannot run here: {reason}")
    lib = ctypes.CDLL(str(build_library(_SOURCE, _FLAGS)))
    if lib.ebc_amx_request() != 0:
        raise RuntimeError("the kernel refused AMX tile data (arch_prctl ARCH_REQ_XCOMP_PERM failed)")
    lib.ebc_sarl_forward.restype = ctypes.c_int
    return lib


def _round_up(x: int, m: int) -> int:
    return -(-x // m) * m


def pack_vnni(weight: torch.Tensor) -> torch.Tensor:
    """``weight [out, in]`` (an ``nn.Linear``'s) → bfloat16 ``[⌈out/16⌉, ⌈in/32⌉, 16, 32]``: the
    tiles of ``weightᵀ`` padded with zeros, each 16 pairs of input rows × 16 outputs, a pair's two
    values side by side, as AMX's bfloat16 product reads its second operand."""
    out, inp = weight.shape
    kp, np_ = _round_up(inp, 32), _round_up(out, 16)
    padded = weight.new_zeros(kp, np_, dtype=torch.float32)
    padded[:inp, :out] = weight.detach().float().T
    tiles = padded.view(kp // 32, 16, 2, np_ // 16, 16)  # k tile, pair, parity, n tile, column
    return tiles.permute(3, 0, 1, 4, 2).reshape(np_ // 16, kp // 32, 16, 32).to(torch.bfloat16)


class _Layer(ctypes.Structure):
    _fields_ = [("inp", ctypes.c_int64), ("out", ctypes.c_int64), ("kp", ctypes.c_int64),
                ("np", ctypes.c_int64), ("w", ctypes.c_void_p), ("b", ctypes.c_void_p)]


class _Net(ctypes.Structure):
    _fields_ = [("input_dim", ctypes.c_int64), ("robot_features", ctypes.c_int64),
                ("with_global_state", ctypes.c_int64), ("n_mlp1", ctypes.c_int64),
                ("n_att_mid", ctypes.c_int64), ("n_mlp2_hidden", ctypes.c_int64),
                ("n_mlp3_hidden", ctypes.c_int64), ("mlp1", ctypes.POINTER(_Layer)),
                ("att_g", _Layer), ("att_m", _Layer), ("att_mid", ctypes.POINTER(_Layer)),
                ("att_head", ctypes.c_void_p), ("att_head_b", ctypes.c_float),
                ("mlp2_hidden", ctypes.POINTER(_Layer)), ("mlp2_last", _Layer),
                ("mlp3_hidden", ctypes.POINTER(_Layer)), ("mlp3_head", ctypes.c_void_p),
                ("mlp3_head_b", ctypes.c_float)]


class AmxSarl(nn.Module):
    """``forward(features [E, N, F], present [E, N]) → value [E]`` (float32) of a frozen bfloat16
    copy of the SARL / EB-CADRL ``network``, through the fused AMX kernel.

    The weights are cast to bfloat16 and packed once, here: later changes to ``network`` are not
    seen. ``features`` are float32 (cast to bfloat16 inside, as ``FrozenValueNetwork`` casts them),
    with N ≥ 1 slots; ``present`` is bool. Threads: ``torch.get_num_threads()`` at each call.
    """

    def __init__(self, network: nn.Module) -> None:
        super().__init__()
        reason = unsupported_network(network)
        if reason is not None:
            raise ValueError(f"AmxSarl: {reason}")
        lib = _library()  # fails here, with the reason, where the kernel cannot run
        self._forward = lib.ebc_sarl_forward
        self.input_dim = network.input_dim
        self._keep: list[torch.Tensor] = []  # every buffer the C structs point into

        mlp1, att, mlp2, mlp3 = network.mlp1, network.attention, network.mlp2, network.mlp3
        g_dim = mlp1[-1].out_features
        first = att[0]
        net = _Net(input_dim=network.input_dim, robot_features=ROBOT_FEATURES,
                   with_global_state=int(network.with_global_state), n_mlp1=len(mlp1),
                   n_att_mid=len(att) - 2, n_mlp2_hidden=len(mlp2) - 1, n_mlp3_hidden=len(mlp3) - 1)
        net.mlp1 = self._layers(list(mlp1))
        net.att_g = self._layer(first.weight[:, :g_dim], first.bias)
        net.att_m = self._layer(first.weight[:, g_dim:], None) if network.with_global_state else _Layer()
        net.att_mid = self._layers(list(att[1:-1]))
        net.att_head, net.att_head_b = self._head(att[-1])
        net.mlp2_hidden = self._layers(list(mlp2[:-1]))
        net.mlp2_last = self._layer(mlp2[-1].weight, mlp2[-1].bias)
        net.mlp3_hidden = self._layers(list(mlp3[:-1]))
        net.mlp3_head, net.mlp3_head_b = self._head(mlp3[-1])
        self._net = net

    def _tensor(self, t: torch.Tensor) -> int:
        self._keep.append(t)
        return t.data_ptr()

    def _layer(self, weight: torch.Tensor, bias: torch.Tensor | None) -> _Layer:
        out, inp = weight.shape
        b = None
        if bias is not None:  # bfloat16 like the weights, in float32 for the epilogue, zeros past out
            b = torch.zeros(_round_up(out, 16))
            b[:out] = bias.detach().to(torch.bfloat16).float()
            b = self._tensor(b)
        return _Layer(inp=inp, out=out, kp=_round_up(inp, 32), np=_round_up(out, 16),
                      w=self._tensor(pack_vnni(weight.detach().to(torch.bfloat16))), b=b)

    def _layers(self, layers: list[nn.Linear]) -> ctypes.Array:
        array = (_Layer * max(len(layers), 1))(*(self._layer(lin.weight, lin.bias) for lin in layers))
        self._keep.append(array)
        return ctypes.cast(array, ctypes.POINTER(_Layer))

    def _head(self, layer: nn.Linear) -> tuple[int, float]:
        """A width-1 layer as a float32 vector (padded to 16) and bias: the network's float32 head
        on its bfloat16 weights."""
        w = torch.zeros(_round_up(layer.in_features, 16))
        w[: layer.in_features] = layer.weight.detach()[0].to(torch.bfloat16).float()
        bias = 0.0 if layer.bias is None else float(layer.bias.detach().to(torch.bfloat16).float())
        return self._tensor(w), bias

    def forward(self, features: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
        e, n, f = features.shape
        if f != self.input_dim:
            raise ValueError(f"AmxSarl: features have {f} columns, input_dim is {self.input_dim}")
        if n == 0:  # the robot's columns are read from a slot (flatten_rows makes N = 0 one absent slot)
            raise ValueError("AmxSarl: features have no entity slots (N = 0); pass them through flatten_rows")
        x = features.detach().to(torch.float32).contiguous()
        mask = present.detach().to(torch.bool).contiguous()
        value = torch.empty(e, dtype=torch.float32)
        if e == 0:
            return value
        status = self._forward(ctypes.byref(self._net), ctypes.c_void_p(x.data_ptr()),
                               ctypes.c_void_p(mask.data_ptr()), ctypes.c_int64(e), ctypes.c_int64(n),
                               ctypes.c_void_p(value.data_ptr()),
                               ctypes.c_int64(max(1, _BLOCK_ROWS // n)),
                               ctypes.c_int(torch.get_num_threads()))
        if status != 0:
            raise MemoryError("AmxSarl: the kernel could not allocate its workspace")
        return value
