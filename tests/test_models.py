"""Value networks: parity with the authors' checkpoints, masking, batching, factory and loaders."""

from __future__ import annotations

import json

import pytest
import torch
from omegaconf import OmegaConf

from ebcadrl.models import (
    CADRL,
    LSTMRL,
    SARL,
    ModelConfig,
    build_value_network,
    load_release_checkpoint,
    load_value_network_weights,
)
from ebcadrl.models.features import DISTANCE_FEATURE, ROBOT_FEATURES, zero_absent
from ebcadrl.models.sarl import entity_weighted_sum, float32_head, run_mlp

# The authors' values are float32 forward passes of the same weights; only the summation order
# differs (split attention layer, masked mean), which moves the last bits: ~1e-7 on values ~0.3.
PARITY_TOL = 1e-5
# Absent entities contribute exact zeros; only BLAS blocking over a different row count can move
# the last bit of a float32 result.
PAD_TOL = 1e-6

EB_CADRL_CKPT = "eb-cadrl_rl_model_val_state_dict.pt"
SARL_GP_CKPT = "sarl-gp_rl_model_val_state_dict.pt"


@pytest.fixture(scope="module")
def reference(ebcadrl_reference):
    states = json.loads((ebcadrl_reference / "joint_states.json").read_text())["states"]

    def stack(key):
        return torch.tensor([s[key] for s in states], dtype=torch.float32)

    return {
        "dir": ebcadrl_reference,
        "rotated": stack("rotated"),  # [50, 30, 17]
        "rotated_sarl_gp": stack("rotated_sarl_gp"),  # [50, 30, 13]
        "value": stack("value"),  # [50]
        "value_sarl_gp": stack("value_sarl_gp"),
        "attention": stack("attention"),  # [50, 30]
    }


def _state_rows(lead, n, f, generator):
    """Plausible feature rows: robot columns shared by the rows of one joint state."""
    rows = torch.randn(*lead, n, f, generator=generator)
    robot = torch.randn(*lead, 1, ROBOT_FEATURES, generator=generator)
    rows[..., :ROBOT_FEATURES] = robot
    rows[..., DISTANCE_FEATURE] = rows[..., DISTANCE_FEATURE].abs() * 3
    if f == 17:
        rows[..., 13:] = torch.nn.functional.one_hot(torch.randint(0, 4, (*lead, n), generator=generator), 4)
    return rows


def _networks():
    torch.manual_seed(0)
    return {
        "sarl17": SARL(17),
        "sarl13": SARL(13),
        "sarl_no_global": SARL(13, with_global_state=False),
        "cadrl": CADRL(13),
        "lstm_rl": LSTMRL(13),
    }


def _input_dim(net):
    return net.input_dim


# ---------------------------------------------------------------- parity with the authors' networks


@pytest.mark.parametrize(
    "ckpt,dim,features,values",
    [(EB_CADRL_CKPT, 17, "rotated", "value"), (SARL_GP_CKPT, 13, "rotated_sarl_gp", "value_sarl_gp")],
)
def test_release_checkpoint_reproduces_values(reference, ckpt, dim, features, values):
    model = load_release_checkpoint(SARL(dim), reference["dir"] / ckpt).eval()
    x, expected = reference[features], reference[values]
    present = torch.ones(x.shape[:2], dtype=torch.bool)
    worst_v = worst_a = 0.0
    with torch.no_grad():
        for i in range(x.shape[0]):  # the authors' input shape: [1, 30, F], all present
            value, attention = model(x[i : i + 1], present[i : i + 1], return_attention=True)
            assert value.shape == (1, 1) and attention.shape == (1, 30)
            worst_v = max(worst_v, (value[0, 0] - expected[i]).abs().item())
            if dim == 17:
                worst_a = max(worst_a, (attention[0] - reference["attention"][i]).abs().max().item())
        batched = model(x, present)[:, 0]
    assert worst_v <= PARITY_TOL, f"worst value error {worst_v:.3g}"
    assert worst_a <= PARITY_TOL, f"worst attention error {worst_a:.3g}"
    torch.testing.assert_close(batched, expected, atol=PARITY_TOL, rtol=0)


def test_release_checkpoint_through_init_from(reference):
    """``model.init_from`` detects the release format; the lookahead-sized input is chunked."""
    model = build_value_network(
        ModelConfig(name="sarl", entity_type=True, init_from=str(reference["dir"] / EB_CADRL_CKPT))
    )
    assert isinstance(model, SARL) and model.entity_type
    x = reference["rotated"]
    present = torch.ones(x.shape[:2], dtype=torch.bool)
    model.chunk_rows = 64  # 2 joint states per chunk: exercises the chunked path
    with torch.no_grad():
        value, attention = model(x, present, return_attention=True)
    torch.testing.assert_close(value[:, 0], reference["value"], atol=PARITY_TOL, rtol=0)
    torch.testing.assert_close(attention, reference["attention"], atol=PARITY_TOL, rtol=0)


def test_bfloat16_autocast_close_to_reference(reference):
    model = load_release_checkpoint(SARL(17), reference["dir"] / EB_CADRL_CKPT)
    x = reference["rotated"]
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        value = model(x, torch.ones(x.shape[:2], dtype=torch.bool))
    # bfloat16 keeps 8 significant bits (~4e-3 relative per rounding) over 9 layers; values are ~0.1-0.3.
    assert (value.float()[:, 0] - reference["value"]).abs().max() < 0.02


# ---------------------------------------------------------------- architecture


def test_sarl_layer_shapes_follow_the_paper():
    shapes = {k: tuple(v.shape) for k, v in SARL(17).state_dict().items() if k.endswith("weight")}
    assert shapes == {
        "mlp1.0.weight": (300, 17),
        "mlp1.1.weight": (200, 300),
        "mlp2.0.weight": (200, 200),
        "mlp2.1.weight": (100, 200),
        "attention.0.weight": (200, 400),
        "attention.1.weight": (200, 200),
        "attention.2.weight": (1, 200),
        "mlp3.0.weight": (300, 106),
        "mlp3.1.weight": (200, 300),
        "mlp3.2.weight": (200, 200),
        "mlp3.3.weight": (1, 200),
    }
    custom = SARL(13, mlp1=(64, 32), mlp2=(32, 16), attention=(24,), mlp3=(40,))
    assert custom.attention[0].weight.shape == (24, 64) and custom.mlp3[0].weight.shape == (40, 22)


def test_sarl_matches_a_plain_reimplementation():
    """The split attention layer and masked ops equal the textbook formula on random weights."""
    torch.manual_seed(1)
    net = SARL(17)
    g = torch.Generator().manual_seed(1)
    x = _state_rows((3,), 9, 17, g)
    present = torch.tensor([[True] * 9, [True] * 5 + [False] * 4, [False, True] * 4 + [True]])
    relu = torch.relu
    with torch.no_grad():
        value, attention = net(x, present, return_attention=True)
        for b in range(3):
            rows = x[b, present[b]]
            gi = relu(net.mlp1[1](relu(net.mlp1[0](rows))))
            hi = net.mlp2[1](relu(net.mlp2[0](gi)))
            inp = torch.cat([gi, gi.mean(0, keepdim=True).expand_as(gi)], dim=-1)
            alpha = net.attention[2](relu(net.attention[1](relu(net.attention[0](inp)))))[:, 0]
            w = torch.softmax(alpha, 0)
            c = (w[:, None] * hi).sum(0)
            joint = torch.cat([x[b, 0, :6], c])
            v = joint
            for k, layer in enumerate(net.mlp3):
                v = layer(v) if k == len(net.mlp3) - 1 else relu(layer(v))
            torch.testing.assert_close(value[b], v, atol=1e-6, rtol=0)
            torch.testing.assert_close(attention[b, present[b]], w, atol=1e-6, rtol=0)
            assert torch.all(attention[b, ~present[b]] == 0)


def test_cadrl_is_the_min_of_pairwise_values():
    torch.manual_seed(2)
    net = CADRL(13)
    g = torch.Generator().manual_seed(2)
    x = _state_rows((4,), 6, 13, g)
    present = torch.rand(4, 6, generator=g) > 0.3
    present[:, 0] = True
    with torch.no_grad():
        value = net(x, present)[:, 0]
        pair = net.pairwise(x)
    expected = pair.masked_fill(~present, torch.inf).amin(-1)
    torch.testing.assert_close(value, expected, atol=1e-6, rtol=0)


def test_lstm_reads_entities_from_farthest_to_closest():
    torch.manual_seed(3)
    net = LSTMRL(13)
    g = torch.Generator().manual_seed(3)
    x = _state_rows((2,), 7, 13, g)
    present = torch.tensor([[True] * 7, [True, False, True, True, False, True, False]])
    with torch.no_grad():
        value = net(x, present)[:, 0]
        for b in range(2):
            rows = x[b, present[b]]
            order = rows[:, DISTANCE_FEATURE].argsort(descending=True)
            _, (h, _) = net.lstm(rows[order][None])
            v = torch.cat([x[b, 0, :6], h[-1, 0]])
            for k, layer in enumerate(net.mlp):
                v = layer(v) if k == len(net.mlp) - 1 else torch.relu(layer(v))
            torch.testing.assert_close(value[b], v[0], atol=1e-6, rtol=0)


# ---------------------------------------------------------------- masking and batching


@pytest.mark.parametrize("name", ["sarl17", "sarl13", "sarl_no_global", "cadrl", "lstm_rl"])
@pytest.mark.parametrize("garbage", ["random", "huge", "nan"])
def test_absent_entities_change_nothing(name, garbage):
    net = _networks()[name]
    f = _input_dim(net)
    g = torch.Generator().manual_seed(4)
    x = _state_rows((5,), 6, f, g)
    present = torch.ones(5, 6, dtype=torch.bool)
    present[1, 4:] = False  # some envs already padded
    # Insert 5 absent rows at random slots, filled with garbage (robot columns included).
    n_new = 11
    slots = torch.stack([torch.randperm(n_new, generator=g) for _ in range(5)])
    keep = slots[:, :6].sort(-1).values  # where the original rows go, order preserved
    padded = torch.randn(5, n_new, f, generator=g) * 50
    if garbage == "huge":
        padded = padded * 1e35
    elif garbage == "nan":
        padded[..., ::2] = torch.nan
        padded[..., 1::2] = torch.inf
    padded_present = torch.zeros(5, n_new, dtype=torch.bool)
    rows = torch.arange(5)[:, None]
    padded[rows, keep] = x
    padded_present[rows, keep] = present
    with torch.no_grad():
        base = net(x, present)
        out = net(padded, padded_present)
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out, base, atol=PAD_TOL, rtol=0)


@pytest.mark.parametrize("name", ["sarl17", "sarl13", "cadrl", "lstm_rl"])
def test_no_entity_present_is_finite_with_finite_gradients(name):
    net = _networks()[name]
    f = _input_dim(net)
    g = torch.Generator().manual_seed(5)
    x = _state_rows((3,), 4, f, g)
    present = torch.ones(3, 4, dtype=torch.bool)
    present[1] = False
    x[1, 1:] = torch.nan  # garbage in the absent rows (row 0 still holds the robot's features)
    value = net(x, present)
    assert value.shape == (3, 1) and torch.isfinite(value).all()
    value.sum().backward()
    for p in net.parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all()
    # The empty env's value depends on the robot's state only.
    x2 = x.clone()
    x2[1, 0, ROBOT_FEATURES:] = 7.0
    with torch.no_grad():
        assert torch.equal(net(x2, present)[1], value[1].detach())


def test_sarl_empty_crowd_vector_is_zero():
    torch.manual_seed(6)
    net = SARL(13)
    x = _state_rows((1,), 3, 13, torch.Generator().manual_seed(6))
    with torch.no_grad():
        value, attention = net(x, torch.zeros(1, 3, dtype=torch.bool), return_attention=True)
        joint = torch.cat([x[0, 0, :6], torch.zeros(100)])
        v = joint
        for k, layer in enumerate(net.mlp3):
            v = layer(v) if k == len(net.mlp3) - 1 else torch.relu(layer(v))
    assert torch.all(attention == 0)
    torch.testing.assert_close(value[0], v, atol=1e-6, rtol=0)


def test_no_entity_slots_at_all():
    for net in _networks().values():
        f = _input_dim(net)
        with torch.no_grad():
            out = net(torch.randn(2, 0, f), torch.zeros(2, 0, dtype=torch.bool))
        assert out.shape == (2, 1) and torch.isfinite(out).all()


@pytest.mark.parametrize("name", ["sarl17", "sarl13", "cadrl", "lstm_rl"])
def test_leading_dims_and_permutation(name):
    net = _networks()[name]
    f = _input_dim(net)
    g = torch.Generator().manual_seed(7)
    x = _state_rows((4, 3), 8, f, g)
    present = torch.rand(4, 3, 8, generator=g) > 0.25
    with torch.no_grad():
        out = net(x, present)
        flat = net(x.view(12, 8, f), present.view(12, 8))
        perm = torch.randperm(8, generator=g)
        shuffled = net(x[..., perm, :], present[..., perm])
        single = torch.stack([net(x[i, j], present[i, j]) for i in range(4) for j in range(3)])
    assert out.shape == (4, 3, 1)
    torch.testing.assert_close(flat, out.view(12, 1), atol=PAD_TOL, rtol=0)
    torch.testing.assert_close(single, out.view(12, 1), atol=PAD_TOL, rtol=0)
    torch.testing.assert_close(shuffled, out, atol=PAD_TOL, rtol=0)  # sets, not sequences


def test_sarl_chunking_is_invisible():
    torch.manual_seed(8)
    net = SARL(17)
    g = torch.Generator().manual_seed(8)
    x = _state_rows((2, 81), 27, 17, g)
    present = torch.rand(2, 81, 27, generator=g) > 0.2
    with torch.no_grad():
        whole, att = net(x, present, return_attention=True)
        net.chunk_rows = 27 * 10 + 5  # 10 joint states per chunk, a ragged last chunk
        chunked, att_c = net(x, present, return_attention=True)
    torch.testing.assert_close(chunked, whole, atol=PAD_TOL, rtol=0)
    torch.testing.assert_close(att_c, att, atol=PAD_TOL, rtol=0)


def test_compiled_sarl_gives_the_eager_values_and_attention():
    """Compiled for inference, SARL sums over the entity slots unrolled and runs its width-1 heads as
    a product and a sum: the same values and attention as eager (its ``bmm`` and float32 ``linear``),
    with absent and NaN-padded rows, up to float32 summation order. (Compiled with gradients, the
    sums are a broadcast product and a sum: ``test_compiled_updates_give_the_eager_loss_and_gradients``
    in test_train.)"""
    torch.manual_seed(6)
    net = SARL(17)
    g = torch.Generator().manual_seed(6)
    x = _state_rows((4,), 9, 17, g)
    present = torch.ones(4, 9, dtype=torch.bool)
    present[1, 5:] = False
    present[2] = False
    x[1, 5:] = torch.nan
    with torch.no_grad():
        v_eager, a_eager = net(x, present, return_attention=True)
        v_compiled, a_compiled = torch.compile(net, dynamic=False)(x, present, return_attention=True)
    torch.testing.assert_close(v_compiled, v_eager, atol=PAD_TOL, rtol=0)
    torch.testing.assert_close(a_compiled, a_eager, atol=PAD_TOL, rtol=0)
    assert torch.all(a_compiled[2] == 0) and torch.all(a_compiled[1, 5:] == 0)


def test_sarl_pools_before_the_last_layer_of_psi_h():
    """SARL applies ψ_h's last (linear) layer after the attention-weighted sum, once per joint state:
    the crowd vector is the textbook Σ_i w_i ψ_h(g_i) (ψ_h on every entity), with and without
    gradients, and an empty crowd's vector is exactly 0, up to float32 summation order."""
    torch.manual_seed(9)
    net = SARL(17)
    g = torch.Generator().manual_seed(9)
    x = _state_rows((5,), 8, 17, g)
    present = torch.rand(5, 8, generator=g) > 0.3
    present[3] = False
    grad_crowd, weights = net._crowd(x, present)
    with torch.no_grad():
        crowd, _ = net._crowd(x, present)
        rows = run_mlp(net.mlp1, zero_absent(x, present).reshape(40, 17), last_relu=True)
        textbook = (weights[..., None] * run_mlp(net.mlp2, rows).view(5, 8, -1)).sum(1)
    torch.testing.assert_close(crowd, textbook, atol=PAD_TOL, rtol=0)
    torch.testing.assert_close(grad_crowd.detach(), textbook, atol=PAD_TOL, rtol=0)
    assert torch.all(crowd[3] == 0) and torch.all(grad_crowd[3] == 0)


@pytest.mark.parametrize("slots", [5, 70])  # unrolled in an inference graph up to 64 slots
def test_entity_weighted_sum_compiled_and_eager(slots):
    """The weighted sum and its gradients are the textbook ones in every form: eager (``bmm``),
    compiled for inference (unrolled up to 64 slots, a product and a sum beyond) and compiled with
    gradients (a product and a sum)."""
    g = torch.Generator().manual_seed(slots)
    weights = torch.softmax(torch.randn(3, slots, generator=g), dim=-1)
    values = torch.randn(3, slots, 8, generator=g)
    expected = (weights[..., None] * values).sum(1)
    torch.testing.assert_close(entity_weighted_sum(weights, values), expected, atol=PAD_TOL, rtol=0)
    with torch.no_grad():
        compiled = torch.compile(entity_weighted_sum, dynamic=False)(weights, values)
    torch.testing.assert_close(compiled, expected, atol=PAD_TOL, rtol=0)

    def grads(fn):
        w, v = weights.clone().requires_grad_(), values.clone().requires_grad_()
        fn(w, v).square().sum().backward()
        return w.grad, v.grad

    for got, want in zip(grads(torch.compile(entity_weighted_sum, dynamic=False)),
                         grads(lambda w, v: (w[..., None] * v).sum(1)), strict=True):
        torch.testing.assert_close(got, want, atol=PAD_TOL, rtol=0)


def test_float32_head_is_float32_under_bfloat16_autocast():
    """The width-1 heads give float32 outputs from bfloat16 inputs, eager and compiled alike."""
    torch.manual_seed(7)
    layer = torch.nn.Linear(16, 1)
    x = torch.randn(5, 16).bfloat16()
    expected = x.float() @ layer.weight.T + layer.bias
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        eager = float32_head(layer, x)
        compiled = torch.compile(float32_head, dynamic=False)(layer, x)
    for out in (eager, compiled):
        assert out.dtype == torch.float32 and out.shape == (5, 1)
        torch.testing.assert_close(out, expected, atol=PAD_TOL, rtol=0)


def test_sarl_needs_an_attention_hidden_layer():
    with pytest.raises(ValueError, match="attention must have at least one hidden width"):
        SARL(17, attention=())


def test_wrong_feature_width_is_a_clear_error():
    with pytest.raises(ValueError, match="17 columns but the network has input_dim=13"):
        SARL(13)(torch.zeros(1, 3, 17), torch.ones(1, 3, dtype=torch.bool))
    with pytest.raises(ValueError, match="present has shape"):
        CADRL(13)(torch.zeros(2, 3, 13), torch.ones(2, 4, dtype=torch.bool))


# ---------------------------------------------------------------- factory


def test_factory_builds_each_network():
    sarl = build_value_network(ModelConfig())
    assert isinstance(sarl, SARL) and sarl.entity_type and sarl.input_dim == 17
    plain = build_value_network(ModelConfig(entity_type=False, mlp1=[32, 16], mlp2=[16, 8], mlp3=[20]))
    assert plain.input_dim == 13 and not plain.entity_type and plain.mlp3[0].in_features == 6 + 8
    cadrl = build_value_network(ModelConfig(name="cadrl", entity_type=False, cadrl_hidden=[20, 10]))
    assert isinstance(cadrl, CADRL) and [layer.out_features for layer in cadrl.mlp] == [20, 10, 1]
    lstm = build_value_network({"name": "lstm_rl", "entity_type": False, "lstm_hidden": 12})
    assert isinstance(lstm, LSTMRL) and lstm.lstm.hidden_size == 12 and not lstm.entity_type
    typed_lstm = build_value_network(OmegaConf.structured(ModelConfig(name="lstm_rl")))
    assert typed_lstm.entity_type and typed_lstm.input_dim == 17


def test_factory_errors_name_the_key():
    with pytest.raises(ValueError, match=r"model\.name.*'sarl_gp'"):
        build_value_network(ModelConfig(name="sarl_gp"))
    with pytest.raises(ValueError, match=r"model\.mlp3"):
        build_value_network(ModelConfig(mlp3=[0, 10]))
    with pytest.raises(ValueError, match=r"model\.lstm_hidden"):
        build_value_network(ModelConfig(name="lstm_rl", lstm_hidden=0))


# ---------------------------------------------------------------- loaders


def test_release_checkpoint_into_13_input_network_names_key_and_shapes(reference):
    with pytest.raises(ValueError) as err:
        load_release_checkpoint(SARL(13), reference["dir"] / EB_CADRL_CKPT)
    msg = str(err.value)
    assert "mlp1.0.weight" in msg and "[300, 17]" in msg and "[300, 13]" in msg and "input_dim" in msg


def test_release_loader_reports_missing_and_unexpected_keys(reference):
    state = torch.load(reference["dir"] / EB_CADRL_CKPT, weights_only=True)
    missing = {k: v for k, v in state.items() if k != "mlp3.6.bias"}
    with pytest.raises(ValueError, match=r"missing keys mlp3\.6\.bias \(expected \[1\]\)"):
        load_release_checkpoint(SARL(17), missing)
    extra = {**state, "mlp3.8.weight": torch.zeros(1, 1)}
    with pytest.raises(ValueError, match=r"unexpected keys mlp3\.8\.weight \[1, 1\]"):
        load_release_checkpoint(SARL(17), extra)
    with pytest.raises(ValueError, match="SARL"):
        load_release_checkpoint(CADRL(13), state)


def test_own_checkpoint_round_trip(tmp_path):
    torch.manual_seed(9)
    src = SARL(13)
    flat, nested = tmp_path / "flat.pt", tmp_path / "nested.pt"
    torch.save(src.state_dict(), flat)
    torch.save({"value_network": src.state_dict(), "episode": torch.tensor(3)}, nested)
    x = _state_rows((2,), 5, 13, torch.Generator().manual_seed(9))
    present = torch.ones(2, 5, dtype=torch.bool)
    for path in (flat, nested):
        dst = load_value_network_weights(SARL(13), path)
        with torch.no_grad():
            assert torch.equal(dst(x, present), src(x, present))
    lstm = build_value_network(ModelConfig(name="lstm_rl", entity_type=False))
    torch.save({"model": lstm.state_dict()}, tmp_path / "lstm.pt")
    again = build_value_network(
        ModelConfig(name="lstm_rl", entity_type=False, init_from=str(tmp_path / "lstm.pt"))
    )
    for a, b in zip(lstm.state_dict().values(), again.state_dict().values(), strict=True):
        assert torch.equal(a, b)


def test_init_from_another_model_fails_clearly(tmp_path, reference):
    cadrl_path = tmp_path / "cadrl.pt"
    torch.save(CADRL(13).state_dict(), cadrl_path)
    with pytest.raises(
        ValueError, match=r"model\.init_from: .*does not fit SARL.*missing keys mlp1\.0\.weight"
    ):
        build_value_network(ModelConfig(name="sarl", entity_type=False, init_from=str(cadrl_path)))
    with pytest.raises(ValueError, match=r"model\.init_from: .*does not fit CADRL.*unexpected keys"):
        build_value_network(
            ModelConfig(name="cadrl", entity_type=False, init_from=str(reference["dir"] / SARL_GP_CKPT))
        )
    typed = tmp_path / "typed.pt"
    torch.save(SARL(17).state_dict(), typed)
    with pytest.raises(
        ValueError, match=r"mlp1\.0\.weight has shape \[300, 17\] but SARL expects \[300, 13\]"
    ):
        build_value_network(ModelConfig(entity_type=False, init_from=str(typed)))
    with pytest.raises(ValueError, match="checkpoint not found"):
        build_value_network(ModelConfig(init_from=str(tmp_path / "nope.pt")))
    torch.save({"optimizer": {"lr": 0.1}}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="holds no value-network state_dict"):
        load_value_network_weights(SARL(17), tmp_path / "other.pt")
