"""Robot-centric features: parity with the authors' ``rotate`` and shape/batch behaviour."""

from __future__ import annotations

import json
import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from ebcadrl.models.features import (
    ENTITY_FEATURES,
    ROBOT_FEATURES,
    TYPED_ENTITY_FEATURES,
    robot_centric_features,
    state_chunks,
)
from ebcadrl.sim.entities import NUM_ENTITY_TYPES, EntityType

# float32 trig and norms of values up to ~12 m: rounding is ~1e-6, the spec asks for 1e-5.
TOL = 1e-5


def _features_from_raw(raw: torch.Tensor, typed: bool) -> torch.Tensor:
    """Our features from the reference ``raw`` layout ``[..., N, 15]`` (robot columns repeat per row)."""
    robot = raw[..., 0, :]
    return robot_centric_features(
        robot_position=robot[..., 0:2],
        robot_velocity=robot[..., 2:4],
        robot_goal=robot[..., 5:7],
        robot_radius=robot[..., 4],
        robot_v_pref=robot[..., 7],
        entity_position=raw[..., 9:11],
        entity_velocity=raw[..., 11:13],
        entity_radius=raw[..., 13],
        entity_type=raw[..., 14].long() if typed else None,
    )


@pytest.fixture(scope="module")
def joint_states(ebcadrl_reference):
    return json.loads((ebcadrl_reference / "joint_states.json").read_text())["states"]


def test_constants():
    assert (ROBOT_FEATURES, ENTITY_FEATURES, TYPED_ENTITY_FEATURES) == (6, 13, 17)


@pytest.mark.parametrize("typed,key,width", [(True, "rotated", 17), (False, "rotated_sarl_gp", 13)])
def test_reproduces_reference_rotate(joint_states, typed, key, width):
    assert len(joint_states) == 50
    worst = 0.0
    for state in joint_states:
        raw = torch.tensor(state["raw"], dtype=torch.float32)  # [30, 15]
        assert torch.all(raw[:, :9] == raw[:1, :9]), "robot columns repeat in every raw row"
        expected = torch.tensor(state[key], dtype=torch.float32)
        ours = _features_from_raw(raw, typed)
        assert ours.shape == (30, width) and ours.dtype == torch.float32
        worst = max(worst, (ours - expected).abs().max().item())
    assert worst <= TOL, f"worst |Δ| = {worst:.3g} over 50 joint states"


def test_reference_batched_equals_per_state(joint_states):
    raw = torch.tensor([s["raw"] for s in joint_states], dtype=torch.float32)  # [50, 30, 15]
    expected = torch.tensor([s["rotated"] for s in joint_states], dtype=torch.float32)
    batched = _features_from_raw(raw.view(5, 10, 30, 15), typed=True)
    assert batched.shape == (5, 10, 30, 17)
    torch.testing.assert_close(batched.view(50, 30, 17), expected, atol=TOL, rtol=0)


def _random_inputs(lead: tuple[int, ...], n: int, generator: torch.Generator):
    def r(*shape, scale=5.0):
        return (torch.rand(*shape, generator=generator) * 2 - 1) * scale

    return dict(
        robot_position=r(*lead, 2),
        robot_velocity=r(*lead, 2, scale=1.0),
        robot_goal=r(*lead, 2),
        robot_radius=torch.rand(*lead, generator=generator) * 0.3 + 0.1,
        robot_v_pref=torch.rand(*lead, generator=generator) + 0.5,
        entity_position=r(*lead, n, 2),
        entity_velocity=r(*lead, n, 2, scale=1.5),
        entity_radius=torch.rand(*lead, n, generator=generator) * 0.6 + 0.1,
        entity_type=torch.randint(0, NUM_ENTITY_TYPES, (*lead, n), generator=generator),
    )


def test_geometry_of_the_frame():
    """Goal along +y: the frame is the world rotated by -90°, so world +y maps to +x."""
    f = robot_centric_features(
        robot_position=torch.tensor([1.0, 2.0]),
        robot_velocity=torch.tensor([0.0, 0.5]),
        robot_goal=torch.tensor([1.0, 6.0]),
        robot_radius=torch.tensor(0.3),
        robot_v_pref=torch.tensor(0.6),
        entity_position=torch.tensor([[3.0, 2.0], [1.0, 5.0]]),
        entity_velocity=torch.tensor([[-1.0, 0.0], [0.0, 0.0]]),
        entity_radius=torch.tensor([0.2, 0.4]),
        entity_type=torch.tensor([int(EntityType.CHILD), int(EntityType.OBSTACLE)]),
    )
    assert f.shape == (2, 17)
    # robot: d_g 4, v_pref, θ = 0, r, velocity along the goal direction
    torch.testing.assert_close(
        f[:, :6], torch.tensor([[4.0, 0.6, 0.0, 0.3, 0.5, 0.0]] * 2), atol=1e-6, rtol=0
    )
    # entity 0 is 2 m to the world right of the robot: to the robot's right, i.e. frame -y
    torch.testing.assert_close(
        f[0, 6:13], torch.tensor([0.0, -2.0, 0.0, 1.0, 0.2, 2.0, 0.5]), atol=1e-6, rtol=0
    )
    torch.testing.assert_close(
        f[1, 6:13], torch.tensor([3.0, 0.0, 0.0, 0.0, 0.4, 3.0, 0.7]), atol=1e-6, rtol=0
    )
    assert f[0, 13:].tolist() == [0.0, 0.0, 1.0, 0.0] and f[1, 13:].tolist() == [0.0, 0.0, 0.0, 1.0]


def test_invariant_to_a_rigid_motion_of_the_world():
    """The features are robot-centric: rotating and translating the whole scene changes nothing."""
    g = torch.Generator().manual_seed(0)
    inputs = _random_inputs((4,), 7, g)
    angle = 0.7
    rot = torch.tensor([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    shift = torch.tensor([3.0, -1.5])
    moved = dict(inputs)
    for key in ("robot_position", "robot_goal", "entity_position"):
        moved[key] = inputs[key] @ rot.T + shift
    for key in ("robot_velocity", "entity_velocity"):
        moved[key] = inputs[key] @ rot.T
    torch.testing.assert_close(
        robot_centric_features(**moved), robot_centric_features(**inputs), atol=1e-5, rtol=0
    )


def test_leading_dims_and_robot_columns():
    g = torch.Generator().manual_seed(1)
    inputs = _random_inputs((3, 5), 6, g)
    f = robot_centric_features(**inputs)
    assert f.shape == (3, 5, 6, 17) and f.dtype == torch.float32
    assert torch.equal(
        f[..., :ROBOT_FEATURES], f[..., :1, :ROBOT_FEATURES].expand_as(f[..., :ROBOT_FEATURES])
    )
    assert torch.all(f[..., 2] == 0), "θ is 0 for the holonomic robot"
    for i in range(3):
        for j in range(5):
            one = robot_centric_features(**{k: v[i, j] for k, v in inputs.items()})
            assert torch.equal(one, f[i, j])
    plain = robot_centric_features(**{**inputs, "entity_type": None})
    assert plain.shape == (3, 5, 6, 13) and torch.equal(plain, f[..., :13])
    assert torch.all(f[..., 13:].sum(-1) == 1)


def test_out_of_range_type_gives_zero_one_hot():
    g = torch.Generator().manual_seed(2)
    inputs = _random_inputs((2,), 3, g)
    inputs["entity_type"] = torch.tensor([[0, 3, -1], [4, 1, 2]])
    f = robot_centric_features(**inputs)
    assert f[0, 2, 13:].sum() == 0 and f[1, 0, 13:].sum() == 0
    assert f[0, 1, 16] == 1 and f[1, 2, 15] == 1


def test_robot_on_its_goal_is_finite():
    g = torch.Generator().manual_seed(3)
    inputs = _random_inputs((2,), 3, g)
    inputs["robot_goal"] = inputs["robot_position"].clone()
    f = robot_centric_features(**inputs)
    assert torch.isfinite(f).all() and torch.all(f[..., 0] == 0)


@pytest.mark.cuda
def test_cuda_matches_cpu():
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    g = torch.Generator().manual_seed(4)
    inputs = _random_inputs((8, 81), 27, g)
    cpu = robot_centric_features(**inputs)
    gpu = robot_centric_features(**{k: v.cuda() for k, v in inputs.items()})
    assert gpu.device.type == "cuda" and gpu.dtype == torch.float32
    torch.testing.assert_close(gpu.cpu(), cpu, atol=1e-5, rtol=0)


@given(states=st.integers(0, 500), chunk_rows=st.integers(1, 5000), entities=st.integers(0, 40))
def test_state_chunks_cover_every_state_once_in_whole_states(states, chunk_rows, entities):
    """The chunks tile 0..states in order; every chunk but the last holds max(1, chunk_rows //
    entities) whole states, so no chunk exceeds chunk_rows entity rows unless one state alone does."""
    chunks = state_chunks(states, chunk_rows, entities)
    covered = [i for c in chunks for i in range(c.start, c.stop)]
    assert covered == list(range(states))
    step = max(1, chunk_rows // max(entities, 1))
    assert all(c.stop - c.start == step for c in chunks[:-1])
    assert all(0 < c.stop - c.start <= step for c in chunks)
