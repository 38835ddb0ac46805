"""Metrics (docs/design.md §6): the episode tracker, CSV records and the aggregates with their intervals."""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from ebcadrl.metrics import (
    CSV_COLUMNS,
    EpisodeRecord,
    EpisodeTracker,
    WeightedScoreConfig,
    bootstrap_ratio_intervals,
    danger_distance_values,
    read_episodes_csv,
    summarize,
    wilson_interval,
    write_episodes_csv,
)
from ebcadrl.objectives.v_learning import step_discount
from ebcadrl.sim.entities import TYPE_NAMES
from ebcadrl.sim.reward import Outcome

INF = math.inf
DT = 0.25
GAMMA = 0.9  # per-step discount used by the hand-computed sequence

# ------------------------------------------------------------------------------------------------
# A hand-built 2-env sequence of 6 steps. Row 0 plays episode A (4 steps, success) then, after a
# mid-batch reset, episode B (2 steps, timeout); row 1 plays one 6-step episode ending in a collision
# with a child. d_by_type columns: adult, bicycle, child, obstacle.
# ------------------------------------------------------------------------------------------------
ROW0_A = dict(
    velocity=[(1, 0), (1, 0), (0, 1), (0, 1)],
    reward=[0.0, -0.02, 0.0, 1.0],
    d=[[1.0, INF, 0.5, 2.0], [0.25, INF, 0.4, 2.0], [0.1, INF, 0.29, 1.5], [0.35, INF, 0.6, 1.0]],
    start=(0.0, 0.0),
)
ROW0_B = dict(
    velocity=[(0, -1), (0.6, -0.8)],
    reward=[0.1, 0.2],
    d=[[0.3, 0.2, INF, INF], [0.5, 0.31, INF, INF]],
    start=(5.0, 5.0),
)
ROW1 = dict(
    velocity=[(0, 0.5)] * 6,
    reward=[0.0] * 5 + [-2.0],
    d=[[0.8, INF, c, INF] for c in (0.5, 0.4, 0.3, 0.2, 0.1, -0.05)],
    start=(0.0, 0.0),
)


def _sequence() -> list[dict[str, torch.Tensor]]:
    """Per-step tensors of the 2-env sequence (float64 so that threshold ties are exact)."""
    row0 = [(ROW0_A, k, 0, k == 3, Outcome.SUCCESS) for k in range(4)]
    row0 += [(ROW0_B, k, 2, k == 1, Outcome.TIMEOUT) for k in range(2)]
    row1 = [(ROW1, k, 1, k == 5, Outcome.COLLISION) for k in range(6)]
    steps = []
    for (ep0, k0, s0, done0, o0), (ep1, k1, s1, done1, o1) in zip(row0, row1, strict=True):
        cols = []
        for ep, k, scene, done, outcome in ((ep0, k0, s0, done0, o0), (ep1, k1, s1, done1, o1)):
            v = np.array(ep["velocity"], dtype=np.float64)
            pos = np.array(ep["start"]) + np.cumsum(v, axis=0) * DT
            prev = pos[k - 1] if k else np.array(ep["start"])
            collided = 2 if done and outcome == Outcome.COLLISION else -1
            cols.append(
                dict(
                    reward=ep["reward"][k],
                    done=done,
                    outcome=int(outcome) if done else 0,
                    collided_type=collided,
                    d_by_type=ep["d"][k],
                    scene_id=scene,
                    position=pos[k],
                    velocity=v[k],
                    prev_position=prev,
                    time=(k + 1) * DT,
                )
            )
        steps.append(
            {
                key: torch.tensor(
                    np.array([cols[0][key], cols[1][key]]), dtype=torch.bool if key == "done" else None
                )
                for key in cols[0]
            }
        )
    return steps


def _tracker(**kwargs) -> EpisodeTracker:
    return EpisodeTracker(2, time_step=DT, discount=GAMMA, **kwargs)


def _run_sequence(tracker: EpisodeTracker) -> list[list[EpisodeRecord]]:
    return [tracker.update_tensors(**step) for step in _sequence()]


def test_step_discount_is_gamma_to_the_dt_vpref():
    assert step_discount(0.9, 0.25, 1.0) == pytest.approx(0.9**0.25, rel=1e-15)
    assert step_discount(0.9, 0.25, 0.6) == pytest.approx(math.exp(0.15 * math.log(0.9)), rel=1e-15)


def test_tracker_emits_episodes_when_they_end():
    emitted = _run_sequence(_tracker())
    assert [len(e) for e in emitted] == [0, 0, 0, 1, 0, 2]
    assert [r.scene_id for r in emitted[5]] == [2, 1]  # rows in order: row 0's episode B, then row 1


def test_tracker_episode_a_hand_computed():
    a = _run_sequence(_tracker())[3][0]
    assert (a.scene_id, a.outcome, a.collided_type, a.steps) == (0, "success", None, 4)
    assert a.time == pytest.approx(1.0, abs=1e-12)
    # Σ γ̄^t r_t with t from 0: 0 + 0.9·(−0.02) + 0 + 0.9³·1
    assert a.discounted_return == pytest.approx(-0.018 + 0.729, abs=1e-12)
    assert a.path_length == pytest.approx(4 * 0.25, abs=1e-12)  # four unit-speed steps of 0.25 s
    assert a.min_distance == pytest.approx({"adult": 0.1, "bicycle": INF, "child": 0.29, "obstacle": 1.0})
    # d_min per step 0.5, 0.25, 0.1, 0.35: two steps under 0.3 m, three under 0.45 m.
    assert a.danger_time == pytest.approx(2 * DT, abs=1e-12)
    assert a.intrusion_time == pytest.approx(3 * DT, abs=1e-12)
    assert a.danger_count == {"adult": 2, "bicycle": 0, "child": 1, "obstacle": 0}
    assert a.danger_sum == pytest.approx({"adult": 0.35, "bicycle": 0.0, "child": 0.29, "obstacle": 0.0})
    np.testing.assert_allclose(a.danger_values["adult"], [0.25, 0.1], rtol=1e-7)  # float32 storage
    np.testing.assert_allclose(a.danger_values["child"], [0.29], rtol=1e-7)
    assert a.danger_values["bicycle"].size == 0 and a.danger_values["adult"].dtype == np.float32
    # v = (1,0),(1,0),(0,1),(0,1): a_2 = 0, a_3 = (−4, 4), a_4 = 0 m/s² → |j_3| = |j_4| = 16√2 m/s³.
    assert a.jerk == pytest.approx(16 * math.sqrt(2), rel=1e-12)


def test_tracker_episode_after_mid_batch_reset_hand_computed():
    b = _run_sequence(_tracker())[5][0]
    assert (b.scene_id, b.outcome, b.collided_type, b.steps) == (2, "timeout", None, 2)
    assert b.time == pytest.approx(0.5, abs=1e-12)  # the env's clock restarted with the episode
    assert b.discounted_return == pytest.approx(0.1 + 0.9 * 0.2, abs=1e-12)  # return restarted at γ̄⁰
    assert b.path_length == pytest.approx(0.5, abs=1e-12)  # from the reset position (5, 5), not row 0's last
    # adult at exactly 0.3 m is not a danger distance (strict 0 < d < 0.3); bicycle 0.2 is.
    assert b.danger_count == {"adult": 0, "bicycle": 1, "child": 0, "obstacle": 0}
    assert b.danger_sum["bicycle"] == pytest.approx(0.2, abs=1e-12)
    assert b.min_distance == pytest.approx({"adult": 0.3, "bicycle": 0.2, "child": INF, "obstacle": INF})
    assert b.danger_time == pytest.approx(DT, abs=1e-12)
    assert b.intrusion_time == pytest.approx(2 * DT, abs=1e-12)
    assert math.isnan(b.jerk)  # 2 steps: no jerk sample
    assert b.danger_values["adult"].size == 0  # nothing of episode A leaked into B


def test_tracker_collision_episode_hand_computed():
    c = _run_sequence(_tracker())[5][1]
    assert (c.scene_id, c.outcome, c.collided_type, c.steps) == (1, "collision", "child", 6)
    assert c.time == pytest.approx(1.5, abs=1e-12)
    assert c.discounted_return == pytest.approx(0.9**5 * -2.0, abs=1e-12)
    assert c.path_length == pytest.approx(6 * 0.125, abs=1e-12)
    assert c.min_distance["child"] == pytest.approx(-0.05, abs=1e-12)  # collisions leave d ≤ 0
    # child d = 0.5 0.4 0.3 0.2 0.1 −0.05: the collision step counts as danger and intrusion, not in DD.
    assert c.danger_time == pytest.approx(3 * DT, abs=1e-12)
    assert c.intrusion_time == pytest.approx(5 * DT, abs=1e-12)
    assert c.danger_count["child"] == 2
    assert c.danger_sum["child"] == pytest.approx(0.3, abs=1e-12)
    assert c.jerk == 0.0  # constant velocity


def test_tracker_thresholds_are_constructor_arguments():
    c = _run_sequence(_tracker(danger_distance=0.45, personal_space=0.15))[5][1]
    assert c.danger_count["child"] == 4  # 0.4 0.3 0.2 0.1
    assert c.danger_time == pytest.approx(5 * DT, abs=1e-12)
    assert c.intrusion_time == pytest.approx(2 * DT, abs=1e-12)  # 0.1 and −0.05


def test_tracker_without_danger_values_keeps_sums():
    a = _run_sequence(_tracker(keep_danger_values=False))[3][0]
    assert a.danger_count["adult"] == 2 and all(v.size == 0 for v in a.danger_values.values())


def test_tracker_from_tensordicts_matches_tensors():
    """``update`` (the env's "next" layout) and ``update_rollout`` ([B, T]) give the same records."""
    seq = _sequence()

    def next_td(s: dict[str, torch.Tensor]) -> TensorDict:
        return TensorDict(
            {
                "reward": s["reward"].float().unsqueeze(-1),
                "done": s["done"].unsqueeze(-1),
                "time": s["time"].float(),
                "robot": {"position": s["position"].float(), "velocity": s["velocity"].float()},
                "info": {
                    "outcome": s["outcome"],
                    "collided_type": s["collided_type"],
                    "d_by_type": s["d_by_type"].float(),
                    "scene_id": s["scene_id"],
                },
            },
            batch_size=[2],
        )

    by_td = []
    tracker = _tracker()
    for s in seq:
        by_td += tracker.update(next_td(s), s["prev_position"].float())
    rollout = torch.stack(
        [
            TensorDict(
                {"robot": {"position": s["prev_position"].float()}, "next": next_td(s)}, batch_size=[2]
            )
            for s in seq
        ],
        dim=1,
    )
    by_rollout = _tracker().update_rollout(rollout)
    reference = [r for e in _run_sequence(_tracker()) for r in e]
    for got in (by_td, by_rollout):
        assert [(r.scene_id, r.outcome, r.steps) for r in got] == [
            (0, "success", 4),
            (2, "timeout", 2),
            (1, "collision", 6),
        ]
        for r, ref in zip(got, reference, strict=True):
            # float32 inputs: agreement to float32 resolution
            assert r.discounted_return == pytest.approx(ref.discounted_return, abs=1e-6)
            assert r.path_length == pytest.approx(ref.path_length, abs=1e-6)
            assert r.danger_count == ref.danger_count


def test_tracker_inactive_rows_are_untouched():
    tracker = _tracker()
    seq = _sequence()
    only_row1 = torch.tensor([False, True])
    emitted = [r for s in seq for r in tracker.update_tensors(**s, active=only_row1)]
    assert [r.scene_id for r in emitted] == [1]
    assert int(tracker._steps[0]) == 0


def test_tracker_reset_discards_partial_episode():
    tracker = _tracker()
    seq = _sequence()
    for s in seq[:3]:
        tracker.update_tensors(**s)
    tracker.reset(torch.tensor([True, False]))
    a = tracker.update_tensors(**seq[3])[0]  # row 0's done: only its last step remains
    assert a.steps == 1 and a.danger_count["adult"] == 0 and a.danger_values["adult"].size == 0
    row1 = [r for s in seq[4:] for r in tracker.update_tensors(**s)][-1]
    assert row1.steps == 6 and row1.danger_count["child"] == 2  # the other row kept its history
    assert row1.danger_values["child"].size == 2


def test_discounted_return_per_env_discount():
    """Constant reward 1 for 5 steps: Σ_{t<5} γ̄^t = (1 − γ̄⁵)/(1 − γ̄), with a different γ̄ per env."""
    g = torch.tensor([step_discount(0.9, 0.25, 1.0), 0.5], dtype=torch.float64)
    tracker = EpisodeTracker(2, time_step=DT, discount=g)
    out = []
    for k in range(5):
        out += tracker.update_tensors(
            reward=torch.ones(2, 1),
            done=torch.full((2, 1), k == 4),
            outcome=torch.full((2,), 3),
            collided_type=torch.full((2,), -1),
            d_by_type=torch.full((2, 4), INF),
            scene_id=torch.arange(2),
            position=torch.zeros(2, 2),
            velocity=torch.zeros(2, 2),
            prev_position=torch.zeros(2, 2),
        )
    for r, gk in zip(out, g.tolist(), strict=True):
        assert r.discounted_return == pytest.approx((1 - gk**5) / (1 - gk), rel=1e-12)
        assert r.time == pytest.approx(5 * DT)  # no clock given: steps·Δt


# --------------------------------------------------------------------------------------------- CSV
def test_csv_round_trip(tmp_path):
    records = [r for e in _run_sequence(_tracker()) for r in e]
    path = write_episodes_csv(records, tmp_path / "episodes.csv")
    with path.open() as f:
        assert f.readline().strip().split(",") == CSV_COLUMNS
    back = read_episodes_csv(path)
    assert len(back) == len(records)
    for r, b in zip(records, back, strict=True):
        for name in (
            "scene_id",
            "outcome",
            "collided_type",
            "time",
            "steps",
            "discounted_return",
            "path_length",
            "min_distance",
            "danger_time",
            "danger_sum",
            "danger_count",
            "intrusion_time",
        ):
            assert getattr(b, name) == getattr(r, name), name  # exact, inf included
        assert b.jerk == r.jerk or (math.isnan(b.jerk) and math.isnan(r.jerk))
        for t in TYPE_NAMES:
            np.testing.assert_array_equal(b.danger_values[t], r.danger_values[t])  # float32-exact


def test_danger_distance_values_concatenates_episodes():
    records = [r for e in _run_sequence(_tracker()) for r in e]
    values = danger_distance_values(records)
    np.testing.assert_allclose(np.sort(values["child"]), [0.1, 0.2, 0.29], rtol=1e-7)
    np.testing.assert_allclose(values["bicycle"], [0.2], rtol=1e-7)
    assert values["obstacle"].size == 0
    assert all(v.size == 0 for v in danger_distance_values([]).values())


# -------------------------------------------------------------------------------------- intervals
@pytest.mark.parametrize("k,n", [(0, 10), (5, 10), (10, 10), (3, 7)])
def test_wilson_closed_form(k, n):
    # Wilson (1927): (p + z²/2n ± z·sqrt(p(1−p)/n + z²/4n²)) / (1 + z²/n), z = Φ⁻¹(0.975).
    z = 1.959963984540054
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(max(0.0, c - h), abs=1e-12) and hi == pytest.approx(min(1.0, c + h), abs=1e-12)


@pytest.mark.parametrize(
    "k,n,ref",
    [
        # Newcombe (1998), Stat. Med. 17:857, Table II, method 3 (Wilson score without continuity correction).
        (81, 263, (0.2553, 0.3662)),
        (15, 148, (0.0624, 0.1605)),
        (0, 20, (0.0, 0.1611)),
        (1, 29, (0.0061, 0.1718)),
        # Symmetric and boundary cases (closed form rounded to 4 places).
        (0, 10, (0.0, 0.2775)),
        (5, 10, (0.2366, 0.7634)),
        (10, 10, (0.7225, 1.0)),
    ],
)
def test_wilson_published_values(k, n, ref):
    lo, hi = wilson_interval(k, n)
    assert (lo, hi) == pytest.approx(ref, abs=5e-5)  # published to 4 decimals


def test_wilson_empty_is_nan():
    assert all(math.isnan(x) for x in wilson_interval(0, 0))


def test_bootstrap_contains_mean_and_is_seeded():
    x = np.random.default_rng(1).exponential(2.0, size=(200, 1))
    w = np.ones_like(x)
    v, lo, hi = bootstrap_ratio_intervals(x, w, n_boot=2000, seed=7)
    assert v[0] == pytest.approx(x.mean(), rel=1e-12)
    assert lo[0] < v[0] < hi[0]
    again = bootstrap_ratio_intervals(x, w, n_boot=2000, seed=7)
    assert (again[1][0], again[2][0]) == (lo[0], hi[0])
    other = bootstrap_ratio_intervals(x, w, n_boot=2000, seed=8)
    assert (other[1][0], other[2][0]) != (lo[0], hi[0])


def test_bootstrap_width_matches_normal_theory():
    """For a large normal sample the percentile interval of the mean ≈ mean ± 1.96·s/√n; 10% covers the
    Monte-Carlo error of 2000 resamples on the 2.5%/97.5% quantiles."""
    x = np.random.default_rng(2).normal(3.0, 1.0, size=(400, 1))
    _, lo, hi = bootstrap_ratio_intervals(x, np.ones_like(x), n_boot=2000, seed=0)
    expected = 2 * 1.959963984540054 * x.std(ddof=1) / math.sqrt(400)
    assert hi[0] - lo[0] == pytest.approx(expected, rel=0.1)


def test_bootstrap_degenerate_cases():
    v, lo, hi = bootstrap_ratio_intervals(np.array([[2.5]]), np.array([[1.0]]), n_boot=50)
    assert (v[0], lo[0], hi[0]) == (2.5, 2.5, 2.5)  # one episode: every resample is that episode
    v, lo, hi = bootstrap_ratio_intervals(np.zeros((5, 1)), np.zeros((5, 1)), n_boot=50)
    assert math.isnan(v[0]) and math.isnan(lo[0]) and math.isnan(hi[0])  # Σw = 0: undefined
    v, lo, hi = bootstrap_ratio_intervals(np.zeros((0, 2)), np.zeros((0, 2)), n_boot=50)
    assert np.isnan(v).all() and np.isnan(lo).all()


# -------------------------------------------------------------------------------------- summarize
def rec(
    outcome: str,
    collided: str | None = None,
    *,
    time: float = 30.0,
    danger_time: float = 0.0,
    dd: dict[str, tuple[float, int]] | None = None,
    ret: float = 0.0,
    path: float = 10.0,
    jerk: float = 1.0,
    min_d: dict[str, float] | None = None,
    intrusion: float = 0.0,
) -> EpisodeRecord:
    dd = dd or {}
    return EpisodeRecord(
        scene_id=0,
        outcome=outcome,
        collided_type=collided,
        time=time,
        steps=int(time / DT),
        discounted_return=ret,
        path_length=path,
        min_distance={t: (min_d or {}).get(t, 1.0) for t in TYPE_NAMES},
        danger_time=danger_time,
        danger_sum={t: dd.get(t, (0.0, 0))[0] for t in TYPE_NAMES},
        danger_count={t: dd.get(t, (0.0, 0))[1] for t in TYPE_NAMES},
        intrusion_time=intrusion,
        jerk=jerk,
    )


def _mixed() -> list[EpisodeRecord]:
    """4 successes, one collision with each type, 2 timeouts."""
    return [
        rec("success", time=20.0, danger_time=0.5, dd={"adult": (0.3, 2)}, ret=0.5, path=10.0),
        rec("success", time=22.0, danger_time=0.0, ret=0.4, path=11.0, jerk=math.nan),
        rec("success", time=24.0, danger_time=1.0, dd={"adult": (0.1, 1), "child": (0.25, 1)}, ret=0.3),
        rec("success", time=26.0, danger_time=0.25, dd={"bicycle": (0.15, 1)}, ret=0.2, jerk=3.0),
        rec("collision", "adult", time=5.0, danger_time=0.25, ret=-1.0, min_d={"adult": -0.01}),
        rec("collision", "bicycle", time=6.0, danger_time=0.5, ret=-1.5, min_d={"bicycle": INF}),
        rec("collision", "child", time=7.0, danger_time=0.75, ret=-2.0, intrusion=2.0),
        rec("collision", "obstacle", time=8.0, danger_time=0.25, ret=-0.5),
        rec("timeout", time=35.0, danger_time=0.0, ret=0.1),
        rec("timeout", time=35.0, danger_time=0.0, ret=0.1),
    ]


def test_summarize_rates_and_ws():
    s = summarize(_mixed(), n_boot=200)
    assert s["episodes"] == 10.0
    assert s["SR"] == 0.4 and s["CR"] == 0.4 and s["timeout_rate"] == 0.2
    for t in TYPE_NAMES:
        assert s[f"CR_{t}"] == 0.1
        assert (s[f"CR_{t}_lo"], s[f"CR_{t}_hi"]) == wilson_interval(1, 10)
    assert (s["SR_lo"], s["SR_hi"]) == wilson_interval(4, 10)
    # paper: SR − CR(A) − 4·CR(C) − 2·CR(B) − 0.5·CR(O) = 0.4 − 0.1 − 0.4 − 0.2 − 0.05
    assert s["WS"] == pytest.approx(-0.35, abs=1e-12)
    assert s["WS_lo"] <= s["WS"] <= s["WS_hi"]
    assert summarize(_mixed(), {"child": 1.0}, n_boot=50)["WS"] == pytest.approx(0.3, abs=1e-12)
    paper = asdict(WeightedScoreConfig())
    assert summarize(_mixed(), paper, n_boot=50)["WS"] == pytest.approx(-0.35, abs=1e-12)
    with pytest.raises(ValueError, match="pedestrian"):
        summarize(_mixed(), {"pedestrian": 1.0})


def test_summarize_means():
    s = summarize(_mixed(), n_boot=500)
    assert s["Time"] == pytest.approx(23.0, abs=1e-12)  # successes only
    assert 20.0 <= s["Time_lo"] <= 23.0 <= s["Time_hi"] <= 26.0
    # DD: over all danger steps of all episodes, not a mean of per-episode means
    assert s["DD_adult"] == pytest.approx(0.4 / 3, abs=1e-12)
    assert s["DD_bicycle"] == pytest.approx(0.15, abs=1e-12)
    assert s["DD_child"] == pytest.approx(0.25, abs=1e-12)
    assert math.isnan(s["DD_obstacle"]) and math.isnan(s["DD_obstacle_lo"])
    assert s["danger_time"] == pytest.approx(3.5 / 10, abs=1e-12)
    assert s["intrusion_time"] == pytest.approx(0.2, abs=1e-12)
    assert s["discounted_return"] == pytest.approx(-3.4 / 10, abs=1e-12)
    assert s["path_length"] == pytest.approx(101.0 / 10, abs=1e-12)
    assert s["jerk"] == pytest.approx((8 * 1.0 + 3.0) / 9, abs=1e-12)  # the NaN episode is left out
    assert s["min_dist_adult"] == pytest.approx((9 * 1.0 - 0.01) / 10, abs=1e-12)
    assert s["min_dist_bicycle"] == pytest.approx(1.0, abs=1e-12)  # absent-type episode (inf) left out
    for key in ("Time", "DD_adult", "danger_time", "discounted_return", "path_length", "jerk"):
        assert s[f"{key}_lo"] <= s[key] <= s[f"{key}_hi"], key
    assert all(isinstance(v, float) for v in s.values())


def test_summarize_is_reproducible_with_seed():
    assert summarize(_mixed(), n_boot=300, seed=3) == pytest.approx(
        summarize(_mixed(), n_boot=300, seed=3), nan_ok=True
    )
    a, b = summarize(_mixed(), n_boot=300, seed=3), summarize(_mixed(), n_boot=300, seed=4)
    assert (a["danger_time_lo"], a["danger_time_hi"]) != (b["danger_time_lo"], b["danger_time_hi"])


def test_summarize_no_success_no_danger():
    s = summarize([rec("collision", "child", time=3.0), rec("timeout")], n_boot=100)
    assert math.isnan(s["Time"]) and math.isnan(s["Time_lo"]) and math.isnan(s["Time_hi"])
    for t in TYPE_NAMES:
        assert math.isnan(s[f"DD_{t}"])
    assert (s["danger_time"], s["danger_time_lo"], s["danger_time_hi"]) == (0.0, 0.0, 0.0)
    assert s["WS"] == pytest.approx(-2.0, abs=1e-12)  # (0 − 4·1)/2 episodes


def test_summarize_all_timeouts():
    s = summarize([rec("timeout") for _ in range(5)], n_boot=100)
    assert (s["SR"], s["CR"], s["timeout_rate"]) == (0.0, 0.0, 1.0)
    assert (s["SR_lo"], s["SR_hi"]) == wilson_interval(0, 5)
    assert (s["WS"], s["WS_lo"], s["WS_hi"]) == (0.0, 0.0, 0.0)
    assert math.isnan(s["Time"])


def test_summarize_empty():
    s = summarize([], n_boot=10)
    assert s["episodes"] == 0.0
    assert all(math.isnan(v) for k, v in s.items() if k != "episodes")


def test_summarize_without_bootstrap():
    s = summarize(_mixed(), n_boot=0)
    assert s["danger_time"] == pytest.approx(0.35, abs=1e-12) and math.isnan(s["danger_time_lo"])
    assert (s["SR_lo"], s["SR_hi"]) == wilson_interval(4, 10)  # Wilson needs no resampling
