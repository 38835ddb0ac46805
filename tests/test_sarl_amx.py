"""The fused AMX kernel of frozen bfloat16 SARL / EB-CADRL inference (``models.kernels.sarl_amx``).

The kernel rounds every layer's output to bfloat16 where the eager bfloat16 network does, but fuses
some additions (one rounding instead of two) and sums in another order. So its values are not those
of eager bfloat16 bit for bit; what the tests ask is that it is as accurate: against float32, its
error is within a small factor of eager bfloat16's own error on the same states.
"""

from __future__ import annotations

import copy
import json

import pytest
import torch

from ebcadrl.models import SARL, load_release_checkpoint
from ebcadrl.models.cadrl import CADRL
from ebcadrl.models.compiled import FrozenValueNetwork, frozen_kernel
from ebcadrl.models.features import DISTANCE_FEATURE, ROBOT_FEATURES
from ebcadrl.models.kernels import sarl_amx
from ebcadrl.models.kernels.sarl_amx import AmxSarl, amx_unavailable, pack_vnni
from ebcadrl.policy.lookahead import PolicyConfig, validate_policy

ARCHITECTURES = {
    "eb_cadrl": dict(input_dim=17),
    "sarl_gp": dict(input_dim=13, with_global_state=False),
    # one hidden attention layer (the score head on psi_alpha's first layer), a one-layer psi_h
    # (the weighted sum of g itself), odd widths that pad every tile
    "small": dict(input_dim=17, mlp1=(33,), mlp2=(21,), attention=(40,), mlp3=(19,)),
    "deep": dict(input_dim=13, mlp1=(48, 40, 36), mlp2=(24, 20, 18), attention=(30, 28, 26), mlp3=(50, 40)),
}


def states(e: int, n: int, f: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """``[e, n, f]`` plausible feature rows (robot columns shared in a joint state, one-hot types) and
    ``present [e, n]`` with ~25% absent; state 0 has no entity present, state 1 only its last slot."""
    gen = torch.Generator().manual_seed(seed)
    rows = torch.randn(e, n, f, generator=gen)
    rows[..., :ROBOT_FEATURES] = torch.randn(e, 1, ROBOT_FEATURES, generator=gen)
    rows[..., DISTANCE_FEATURE] = rows[..., DISTANCE_FEATURE].abs() * 3
    if f == 17:
        rows[..., 13:] = torch.nn.functional.one_hot(torch.randint(0, 4, (e, n), generator=gen), 4)
    present = torch.rand(e, n, generator=gen) < 0.75
    present[0] = False
    if e > 1:
        present[1] = False
        present[1, -1] = True
    return rows, present


def net_of(name: str, seed: int = 0) -> SARL:
    """A random network whose values are not all near 0: the last layers' weights scaled up."""
    torch.manual_seed(seed)
    net = SARL(**ARCHITECTURES[name]).eval()
    with torch.no_grad():
        for layer in (*net.mlp3, net.mlp2[-1]):
            layer.weight.mul_(3)
    return net


def eager_bfloat16(net: SARL, x: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
    """Values ``[E]`` of ``net`` with its weights and inputs cast to bfloat16, as the frozen copy is."""
    with torch.no_grad():
        return copy.deepcopy(net).to(torch.bfloat16)(x.to(torch.bfloat16), present)[:, 0].float()


def test_pack_vnni_layout():
    """Tile (n, k) holds rows 32k..32k+31 of Wᵀ and its columns 16n..16n+15, row pairs interleaved:
    element [n, k, p, c, parity] = Wᵀ[32k + 2p + parity, 16n + c]; zeros past the real sizes."""
    weight = torch.randn(37, 50)  # [out, in]: 3 column tiles (48), 2 k tiles (64)
    tiles = pack_vnni(weight)
    assert tiles.shape == (3, 2, 16, 32) and tiles.dtype == torch.bfloat16
    element = tiles.view(3, 2, 16, 16, 2)
    expected = torch.zeros(64, 48)
    expected[:50, :37] = weight.T.to(torch.bfloat16).float()
    for n, k, p, c, parity in [(0, 0, 0, 0, 0), (0, 0, 0, 0, 1), (2, 1, 15, 15, 1), (1, 0, 7, 3, 0)]:
        assert element[n, k, p, c, parity].float() == expected[32 * k + 2 * p + parity, 16 * n + c]
    rebuilt = element.permute(1, 2, 4, 0, 3).reshape(64, 48)  # k tile, pair, parity, n tile, column
    assert torch.equal(rebuilt.float(), expected)


@pytest.mark.usefixtures("amx_kernel")
@pytest.mark.parametrize("name", list(ARCHITECTURES))
@pytest.mark.parametrize("e, n", [(1, 1), (17, 27), (40, 5), (23, 40)])
def test_as_accurate_as_eager_bfloat16(name, e, n):
    """Against float32, the kernel's mean error is at most 1.5× and its worst at most 2× eager
    bfloat16's on the same states (both round the same intermediates to bfloat16; the kernel's fused
    additions round once where eager rounds twice). Shapes cover one slot, blocks of 16 states with a
    remainder (17 × 27), blocks that are not whole tiles (40 × 5, 23 × 40), an empty state and a state
    whose only present entity is its last slot."""
    net = net_of(name)
    x, present = states(e, n, net.input_dim)
    with torch.no_grad():
        f32 = net(x, present)[:, 0]
        value = AmxSarl(net)(x, present)
    assert value.shape == (e,) and value.dtype == torch.float32 and torch.isfinite(value).all()
    reference = (eager_bfloat16(net, x, present) - f32).abs()
    error = (value - f32).abs()
    assert error.mean() <= 1.5 * reference.mean() + 1e-6, (error.mean(), reference.mean())
    assert error.max() <= 2 * reference.max() + 1e-6, (error.max(), reference.max())


@pytest.mark.usefixtures("amx_kernel")
def test_the_authors_network_on_the_reference_states(ebcadrl_reference):
    """The authors' trained EB-CADRL network on the reference joint states: within the bound of
    ``test_bfloat16_autocast_close_to_reference`` (0.02 on values of ~0.1–0.3: 8 significant bits
    over 9 layers), and within 2× eager bfloat16's worst error."""
    data = json.loads((ebcadrl_reference / "joint_states.json").read_text())["states"]
    x = torch.tensor([s["rotated"] for s in data], dtype=torch.float32)
    expected = torch.tensor([s["value"] for s in data], dtype=torch.float32)
    net = load_release_checkpoint(SARL(17), ebcadrl_reference / "eb-cadrl_rl_model_val_state_dict.pt").eval()
    present = torch.ones(x.shape[:2], dtype=torch.bool)
    with torch.no_grad():
        value = AmxSarl(net)(x, present)
    error = (value - expected).abs()
    assert error.max() < 0.02
    assert error.max() <= 2 * (eager_bfloat16(net, x, present) - expected).abs().max()


@pytest.mark.usefixtures("amx_kernel")
@pytest.mark.parametrize("garbage", [float("nan"), float("inf"), 1e30])
def test_absent_rows_change_nothing(garbage):
    """Whatever absent rows hold, the values are bit for bit those of zeroed absent rows (states with
    no entity present read the robot from row 0, as ``robot_state`` does, so it stays finite here)."""
    net = net_of("eb_cadrl")
    x, present = states(30, 27, 17)
    dirty = x.clone()
    dirty[~present] = garbage
    dirty[0, 0] = x[0, 0]
    kernel = AmxSarl(net)
    with torch.no_grad():
        assert torch.equal(kernel(dirty, present), kernel(x, present))


@pytest.mark.usefixtures("amx_kernel")
def test_no_entity_present_values_the_robot_alone():
    """With no entity present the crowd vector is exactly 0: V = f_v([robot, 0]), whatever the slots
    hold, as in eager bfloat16 to its rounding."""
    net = net_of("eb_cadrl")
    x, _ = states(8, 27, 17)
    present = torch.zeros(8, 27, dtype=torch.bool)
    robot = x[:, 0, :ROBOT_FEATURES].to(torch.bfloat16)
    with torch.no_grad():
        head = copy.deepcopy(net.mlp3).to(torch.bfloat16)
        inputs = torch.cat([robot, torch.zeros(8, net.mlp2[-1].out_features, dtype=torch.bfloat16)], -1)
        for k, layer in enumerate(head):
            inputs = layer(inputs) if k == len(head) - 1 else torch.relu(layer(inputs))
        value = AmxSarl(net)(x, present)
    torch.testing.assert_close(value, inputs[:, 0].float(), atol=0.02, rtol=0.02)
    x[..., ROBOT_FEATURES:] = 0
    with torch.no_grad():
        assert torch.equal(AmxSarl(net)(x, present), value)


@pytest.mark.usefixtures("amx_kernel")
def test_threads_split_the_blocks_without_changing_values():
    """Blocks are independent, so two threads give the one-thread values bit for bit."""
    net = net_of("eb_cadrl")
    x, present = states(200, 27, 17)
    kernel = AmxSarl(net)
    threads = torch.get_num_threads()
    try:
        with torch.no_grad():
            torch.set_num_threads(1)
            one = kernel(x, present)
            torch.set_num_threads(2)
            two = kernel(x, present)
    finally:
        torch.set_num_threads(threads)
    assert torch.equal(one, two)


@pytest.mark.usefixtures("amx_kernel")
def test_frozen_value_network_runs_the_kernel_on_any_leading_shape():
    """``FrozenValueNetwork(kernel="amx")``: leading dims kept, ``[..., 1]`` out, the kernel's values;
    inference only; later changes to the source network are not seen until ``refreeze``."""
    net = net_of("eb_cadrl")
    frozen = FrozenValueNetwork(net, "bfloat16", kernel="amx")
    assert frozen.kernel == "amx" and frozen.entity_type
    x, present = states(12, 27, 17)
    with torch.no_grad():
        value = frozen(x.view(3, 4, 27, 17), present.view(3, 4, 27))
        assert value.shape == (3, 4, 1)
        assert torch.equal(value.reshape(12), AmxSarl(net)(x, present))
        assert frozen(x[:, :0], present[:, :0]).shape == (12, 1)  # no slots: one absent entity
        with pytest.raises(ValueError, match="no entity slots"):
            AmxSarl(net)(x[:, :0], present[:, :0])
        for p in net.parameters():
            p.mul_(0.5)
        assert torch.equal(frozen(x, present), value.reshape(12, 1))
        frozen.refreeze(net)  # now it takes the new weights
        assert torch.equal(frozen(x, present)[:, 0], AmxSarl(net)(x, present))
    with pytest.raises(RuntimeError, match="inference"):
        frozen(x, present)


def test_kernel_choice_and_its_errors():
    """``auto`` takes the kernel only for bfloat16 SARL networks where AMX can run; asking for ``amx``
    elsewhere, or for an unknown kernel, is an error that says why; ``policy.kernel`` is validated."""
    sarl, cadrl = SARL(17), CADRL(17)
    assert frozen_kernel(sarl, "float32") == "inductor"
    assert frozen_kernel(cadrl, "bfloat16") == "inductor"
    assert frozen_kernel(sarl, "bfloat16", "inductor") == "inductor"
    assert frozen_kernel(sarl, "bfloat16") == ("amx" if amx_unavailable() is None else "inductor")
    with pytest.raises(ValueError, match="precision is 'float32'"):
        frozen_kernel(sarl, "float32", "amx")
    with pytest.raises(ValueError, match="CADRL is not a SARL network"):
        frozen_kernel(cadrl, "bfloat16", "amx")
    with pytest.raises(ValueError, match="kernel must be one of"):
        frozen_kernel(sarl, "bfloat16", "triton")
    with pytest.raises(ValueError, match="AmxSarl: CADRL is not a SARL network"):
        AmxSarl(cadrl)
    with pytest.raises(ValueError, match="f_v"):
        AmxSarl(SARL(17, mlp3=()))
    with pytest.raises(RuntimeError, match="refreeze needs kernel='amx'"):
        FrozenValueNetwork(sarl, "bfloat16", kernel="inductor").refreeze(sarl)
    with pytest.raises(ValueError, match="policy.kernel must be one of"):
        validate_policy(PolicyConfig(kernel="fast"))
    with pytest.raises(ValueError, match="policy.kernel 'amx' runs bfloat16 only"):
        validate_policy(PolicyConfig(kernel="amx", precision="float32"))
    validate_policy(PolicyConfig(kernel="amx", precision="bfloat16"))
    validate_policy(PolicyConfig(kernel="amx"))  # precision auto: bfloat16 where the kernel can run


@pytest.mark.usefixtures("amx_kernel")
def test_the_library_builds_once_into_its_cache(tmp_path):
    """A fresh cache directory gets one compiled library, named by the source's hash; asking again
    reuses it."""
    path = sarl_amx.build_library(tmp_path)
    assert path.parent == tmp_path and path.suffix == ".so" and path.stat().st_size > 0
    built = path.stat().st_mtime_ns
    assert sarl_amx.build_library(tmp_path) == path and path.stat().st_mtime_ns == built
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left behind
