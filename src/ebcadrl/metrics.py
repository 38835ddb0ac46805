"""Evaluation metrics (docs/design.md §6, paper §4.2): per-episode records and their aggregates.

Three layers, independent of any training or evaluation loop:

* ``EpisodeTracker`` accumulates per-env statistics from batched env steps (tensors ``[B]`` on the
  env's device) and emits one ``EpisodeRecord`` per finished episode.
* ``write_episodes_csv`` / ``read_episodes_csv`` store records, one row per episode.
* ``summarize`` turns records into a flat ``dict[str, float]`` with 95% intervals.

Summary keys (each also with ``<key>_lo`` / ``<key>_hi``, the interval bounds; ``episodes`` has none).
Paper metrics keep the paper's abbreviations, the others are snake_case; ``<type>`` is one of
``adult``, ``bicycle``, ``child``, ``obstacle``:

=====================  ====================================================================  ========
key                    meaning                                                               interval
=====================  ====================================================================  ========
``episodes``           number of episodes                                                    —
``SR``                 success rate                                                          Wilson
``CR``                 collision rate (any type)                                             Wilson
``CR_<type>``          rate of collisions with that type                                     Wilson
``timeout_rate``       timeout rate                                                          Wilson
``Time``               mean episode time over successes, s (NaN: no success)                 bootstrap
``DD_<type>``          mean d(e, t) over all steps of all episodes with 0 < d < danger, m     bootstrap
                       (NaN: no such step)
``danger_time``        mean seconds per episode with d_min < danger                          bootstrap
``intrusion_time``     mean seconds per episode with d_min < personal space                  bootstrap
``WS``                 SR − Σ_type w_type·CR_type (paper eq. weighted_score)                 bootstrap
``discounted_return``  mean Σ_t γ̄^t r_t                                                      bootstrap
``path_length``        mean robot path length, m                                             bootstrap
``jerk``               mean episode jerk, m/s³, over episodes where it is defined            bootstrap
``min_dist_<type>``    mean per-episode minimum d(e, t), m, over episodes where the type     bootstrap
                       is present
=====================  ====================================================================  ========

Bootstrap intervals resample whole episodes (percentile method), so ratio metrics such as ``DD`` and
``Time`` are recomputed as ratios in every resample; resamples where a ratio is undefined are left out.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from statistics import NormalDist

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import Tensor

from ebcadrl.sim.entities import NUM_ENTITY_TYPES, TYPE_NAMES
from ebcadrl.sim.reward import Outcome

SUCCESS, COLLISION, TIMEOUT = Outcome.SUCCESS.label, Outcome.COLLISION.label, Outcome.TIMEOUT.label
Z_95 = NormalDist().inv_cdf(0.975)  # 1.95996…


@dataclass
class WeightedScoreConfig:
    """WS = SR − Σ_type weight·CR(type) (paper eq. weighted_score); the defaults are the paper's."""

    adult: float = 1.0
    bicycle: float = 2.0
    child: float = 4.0
    obstacle: float = 0.5


# --------------------------------------------------------------------------------------------- records
@dataclass
class EpisodeRecord:
    """One finished episode.

    outcome: ``"success"``, ``"collision"`` or ``"timeout"`` (``Outcome.label``); collided_type: the type
    name on collision, else None. time (s), steps, discounted_return (Σ_t γ̄^t r_t, t from 0),
    path_length (m). min_distance: per type name, the minimum d(e, t) over the episode (m; +inf if the
    type is absent, ≤ 0 after a collision with it). danger_time / intrusion_time: seconds with d_min <
    the danger / personal-space threshold (a collision step counts, d_min ≤ 0). danger_sum /
    danger_count: per type, Σ and number of steps with 0 < d(e, t) < danger; danger_values: those
    d(e, t) themselves (float32, in step order; empty when the tracker does not keep them). jerk: mean
    |j_t| (m/s³, see ``EpisodeTracker``), NaN when the episode has fewer than 3 steps.
    """

    scene_id: int
    outcome: str
    collided_type: str | None
    time: float
    steps: int
    discounted_return: float
    path_length: float
    min_distance: dict[str, float]
    danger_time: float
    danger_sum: dict[str, float]
    danger_count: dict[str, int]
    intrusion_time: float
    jerk: float
    danger_values: dict[str, np.ndarray] = field(default_factory=dict)

    def to_state(self) -> dict:
        """The record as plain data and tensors (what a ``weights_only`` checkpoint holds)."""
        state = asdict(self)
        state["danger_values"] = {k: torch.from_numpy(np.asarray(v)) for k, v in self.danger_values.items()}
        return state

    @classmethod
    def from_state(cls, state: Mapping) -> EpisodeRecord:
        """The record ``to_state`` described."""
        values = {k: v.numpy() for k, v in state["danger_values"].items()}
        return cls(**{**state, "danger_values": values})


def _float_columns(prefix: str) -> list[str]:
    return [f"{prefix}_{t}" for t in TYPE_NAMES]


CSV_COLUMNS = (
    ["scene_id", "outcome", "collided_type", "time", "steps", "discounted_return", "path_length",
     "danger_time", "intrusion_time", "jerk"]
    + _float_columns("min_dist") + _float_columns("danger_sum") + _float_columns("danger_count")
    + _float_columns("danger_values")
)


def _exact(x: float) -> str:
    return repr(float(x))  # shortest repr that reads back to the same float64 ('inf', 'nan' included)


def _format_values(values: np.ndarray) -> str:
    # Shortest float32 repr that reads back to the same float32.
    return " ".join(np.format_float_positional(v, unique=True, trim="-") for v in values.astype(np.float32))


def write_episodes_csv(records: Iterable[EpisodeRecord], path: str | Path) -> Path:
    """Write records to ``path`` (e.g. ``episodes.csv``), one row per episode, columns ``CSV_COLUMNS``.

    Floats are written exactly (shortest round-trip repr); ``collided_type`` None is an empty cell;
    ``danger_values_<type>`` is a space-separated list. Returns the path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(CSV_COLUMNS)
        for r in records:
            row: list[object] = [r.scene_id, r.outcome, r.collided_type or "", _exact(r.time), r.steps]
            row += [_exact(x) for x in (r.discounted_return, r.path_length, r.danger_time, r.intrusion_time,
                                        r.jerk)]
            row += [_exact(r.min_distance[t]) for t in TYPE_NAMES]
            row += [_exact(r.danger_sum[t]) for t in TYPE_NAMES]
            row += [int(r.danger_count[t]) for t in TYPE_NAMES]
            row += [_format_values(r.danger_values.get(t, np.zeros(0, np.float32))) for t in TYPE_NAMES]
            writer.writerow(row)
    return path


def read_episodes_csv(path: str | Path) -> list[EpisodeRecord]:
    """Read records written by ``write_episodes_csv``."""
    records = []
    with Path(path).open(newline="") as f:
        for row in csv.DictReader(f):
            records.append(
                EpisodeRecord(
                    scene_id=int(row["scene_id"]),
                    outcome=row["outcome"],
                    collided_type=row["collided_type"] or None,
                    time=float(row["time"]),
                    steps=int(row["steps"]),
                    discounted_return=float(row["discounted_return"]),
                    path_length=float(row["path_length"]),
                    min_distance={t: float(row[f"min_dist_{t}"]) for t in TYPE_NAMES},
                    danger_time=float(row["danger_time"]),
                    danger_sum={t: float(row[f"danger_sum_{t}"]) for t in TYPE_NAMES},
                    danger_count={t: int(row[f"danger_count_{t}"]) for t in TYPE_NAMES},
                    intrusion_time=float(row["intrusion_time"]),
                    jerk=float(row["jerk"]),
                    danger_values={
                        t: np.array(row[f"danger_values_{t}"].split(), dtype=np.float32) for t in TYPE_NAMES
                    },
                )
            )
    return records


def danger_distance_values(records: Iterable[EpisodeRecord]) -> dict[str, np.ndarray]:
    """All kept danger distances (0 < d < danger, m) per type name, concatenated over episodes: the
    samples behind the paper's Figure 4 density histograms (``np.histogram(..., density=True)``)."""
    records = list(records)
    return {
        t: np.concatenate([r.danger_values.get(t, np.zeros(0, np.float32)) for r in records] or
                          [np.zeros(0, np.float32)])
        for t in TYPE_NAMES
    }


# --------------------------------------------------------------------------------------------- tracker
class EpisodeTracker:
    """Vectorised per-env episode accumulator.

    Feed it once per env step, after the step, with the step's ``"next"`` TensorDict and the robot
    position before the step (``update``), or with the same data as tensors (``update_tensors``);
    ``update_rollout`` takes a ``[B, T]`` rollout. Every env whose ``done`` is set yields an
    ``EpisodeRecord`` and its row starts over, so auto-resetting batches (TorchRL partial resets) work.

    num_envs: B. time_step: Δt (s). discount: γ̄ per step (``objectives.v_learning.step_discount``),
    a float or a ``[B]`` tensor. danger_distance (m): DD and danger-time threshold; personal_space
    (m): intrusion threshold.
    keep_danger_values: keep each danger distance for ``EpisodeRecord.danger_values``.

    Jerk: with v_t the robot velocity after step t (t = 1..T, the holonomic robot's commanded velocity),
    a_t = (v_t − v_{t−1})/Δt for t ≥ 2 and j_t = (a_t − a_{t−1})/Δt for t ≥ 3; the episode's jerk is the
    mean of |j_t| over t = 3..T (m/s³), NaN for T < 3. Only velocities inside the episode are used, so
    the start from rest does not count.
    """

    def __init__(
        self,
        num_envs: int,
        *,
        time_step: float,
        discount: float | Tensor,
        danger_distance: float = 0.3,
        personal_space: float = 0.45,
        keep_danger_values: bool = True,
        device: torch.device | str | None = None,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if not time_step > 0:
            raise ValueError(f"time_step must be > 0 s, got {time_step}")
        if danger_distance < 0 or personal_space < 0:
            raise ValueError(f"thresholds must be >= 0 m, got {danger_distance}, {personal_space}")
        self.num_envs = int(num_envs)
        self.time_step = float(time_step)
        self.danger_distance = float(danger_distance)
        self.personal_space = float(personal_space)
        self.keep_danger_values = keep_danger_values
        self.device = torch.device("cpu" if device is None else device)
        B, T, dev, f64 = self.num_envs, NUM_ENTITY_TYPES, self.device, torch.float64
        self.discount = torch.as_tensor(discount, dtype=f64, device=dev).expand(B).clone()
        self._ret = torch.zeros(B, dtype=f64, device=dev)
        self._disc_pow = torch.ones(B, dtype=f64, device=dev)
        self._steps = torch.zeros(B, dtype=torch.int64, device=dev)
        self._path = torch.zeros(B, dtype=f64, device=dev)
        self._min_d = torch.full((B, T), math.inf, dtype=f64, device=dev)
        self._danger_steps = torch.zeros(B, dtype=torch.int64, device=dev)
        self._intrusion_steps = torch.zeros(B, dtype=torch.int64, device=dev)
        self._dd_sum = torch.zeros(B, T, dtype=f64, device=dev)
        self._dd_count = torch.zeros(B, T, dtype=torch.int64, device=dev)
        self._last_v = torch.zeros(B, 2, dtype=f64, device=dev)
        self._last_a = torch.zeros(B, 2, dtype=f64, device=dev)
        self._jerk_sum = torch.zeros(B, dtype=f64, device=dev)
        self._jerk_count = torch.zeros(B, dtype=torch.int64, device=dev)
        # Danger distances of unfinished episodes as flat (row, type, value) triples.
        self._pending: list[tuple[Tensor, Tensor, Tensor]] = []

    _STATE = ("_ret", "_disc_pow", "_steps", "_path", "_min_d", "_danger_steps", "_intrusion_steps",
              "_dd_sum", "_dd_count", "_last_v", "_last_a", "_jerk_sum", "_jerk_count")

    def state_dict(self) -> dict[str, Tensor]:
        """The partial episodes (for checkpoints: ``load_state_dict`` continues them exactly)."""
        state = {name: getattr(self, name).clone() for name in self._STATE}
        if self._pending:
            pending = (torch.cat(x) for x in zip(*self._pending, strict=True))
            state.update(zip(("pending_row", "pending_type", "pending_value"), pending, strict=True))
        return state

    def load_state_dict(self, state: Mapping[str, Tensor]) -> None:
        """Put back what ``state_dict`` returned (from a tracker of the same ``num_envs``)."""
        for name in self._STATE:
            if state[name].shape != getattr(self, name).shape:
                raise ValueError(f"tracker state {name} has shape {list(state[name].shape)}, this tracker "
                                 f"{list(getattr(self, name).shape)}")
            setattr(self, name, state[name].to(self.device).clone())
        self._pending = []
        if "pending_row" in state:
            self._pending = [tuple(state[k].to(self.device) for k in ("pending_row", "pending_type",
                                                                      "pending_value"))]

    def reset(self, rows: Tensor | None = None) -> None:
        """Discard the partial episodes of ``rows`` (``[B]`` bool mask; None: all rows)."""
        rows = torch.ones(self.num_envs, dtype=torch.bool, device=self.device) if rows is None else rows
        rows = rows.reshape(self.num_envs).to(self.device, torch.bool)
        r1, r2 = rows, rows.unsqueeze(-1)
        self._ret.masked_fill_(r1, 0.0)
        self._disc_pow.masked_fill_(r1, 1.0)
        self._steps.masked_fill_(r1, 0)
        self._path.masked_fill_(r1, 0.0)
        self._min_d.masked_fill_(r2, math.inf)
        self._danger_steps.masked_fill_(r1, 0)
        self._intrusion_steps.masked_fill_(r1, 0)
        self._dd_sum.masked_fill_(r2, 0.0)
        self._dd_count.masked_fill_(r2, 0)
        self._last_v.masked_fill_(r2, 0.0)
        self._last_a.masked_fill_(r2, 0.0)
        self._jerk_sum.masked_fill_(r1, 0.0)
        self._jerk_count.masked_fill_(r1, 0)
        if self._pending:
            row, typ, val = (torch.cat(x) for x in zip(*self._pending, strict=True))
            keep = ~rows[row]
            self._pending = [(row[keep], typ[keep], val[keep])]

    def update(
        self, next_td: TensorDictBase, prev_position: Tensor, active: Tensor | None = None
    ) -> list[EpisodeRecord]:
        """One env step: ``next_td`` is the step's ``"next"`` TensorDict (batch ``[B]``, the keys of
        ``CrowdNavEnv``: reward, done, time, ("robot", "position"/"velocity"), ("info", "outcome" /
        "collided_type" / "d_by_type" / "scene_id")); ``prev_position`` ``[B, 2]`` m, the robot before
        the step (``td["robot", "position"]`` of the step's root); active: as in ``update_tensors``.
        Returns the records of the episodes that ended at this step."""
        return self.update_tensors(
            reward=next_td["reward"],
            done=next_td["done"],
            outcome=next_td["info", "outcome"],
            collided_type=next_td["info", "collided_type"],
            d_by_type=next_td["info", "d_by_type"],
            scene_id=next_td["info", "scene_id"],
            position=next_td["robot", "position"],
            velocity=next_td["robot", "velocity"],
            prev_position=prev_position,
            time=next_td["time"],
            active=active,
        )

    def update_rollout(self, rollout: TensorDictBase) -> list[EpisodeRecord]:
        """A ``[B, T]`` rollout (root = before each step, ``"next"`` = after), fed step by step."""
        if rollout.batch_dims != 2 or rollout.batch_size[0] != self.num_envs:
            raise ValueError(f"expected a [{self.num_envs}, T] rollout, got {tuple(rollout.batch_size)}")
        records = []
        for t in range(rollout.batch_size[1]):
            step = rollout[:, t]
            records += self.update(step["next"], step["robot", "position"])
        return records

    def update_tensors(
        self,
        *,
        reward: Tensor,
        done: Tensor,
        outcome: Tensor,
        collided_type: Tensor,
        d_by_type: Tensor,
        scene_id: Tensor,
        position: Tensor,
        velocity: Tensor,
        prev_position: Tensor,
        time: Tensor | None = None,
        active: Tensor | None = None,
    ) -> list[EpisodeRecord]:
        """One env step as tensors (``[B]`` or ``[B, 1]`` unless noted).

        reward; done (bool); outcome (``Outcome``; a done row still RUNNING, e.g. truncated by a
        wrapper, counts as a timeout); collided_type (EntityType or −1); d_by_type ``[B, 4]`` m (+inf:
        type absent); scene_id; position / velocity ``[B, 2]`` (after the step, m and m/s);
        prev_position ``[B, 2]`` m; time: s after the step (None: steps·Δt); active: bool rows to count
        (None: all), inactive rows are left untouched and never emit.
        """
        B, dev, f64 = self.num_envs, self.device, torch.float64

        def flat(x: Tensor) -> Tensor:
            return x.reshape(B).to(dev)

        act = torch.ones(B, dtype=torch.bool, device=dev) if active is None else flat(active).bool()
        act2 = act.unsqueeze(-1)
        d = d_by_type.reshape(B, NUM_ENTITY_TYPES).to(dev, f64)
        v = velocity.reshape(B, 2).to(dev, f64)

        self._ret += torch.where(act, self._disc_pow * flat(reward).to(f64), 0.0)
        self._disc_pow = torch.where(act, self._disc_pow * self.discount, self._disc_pow)
        self._steps += act
        step_len = torch.linalg.vector_norm(position.reshape(B, 2).to(dev, f64) - prev_position.reshape(B, 2)
                                            .to(dev, f64), dim=-1)
        self._path += torch.where(act, step_len, 0.0)
        self._min_d = torch.where(act2, torch.minimum(self._min_d, d), self._min_d)
        d_min = d.amin(-1)
        self._danger_steps += act & (d_min < self.danger_distance)
        self._intrusion_steps += act & (d_min < self.personal_space)
        in_danger = act2 & (d > 0) & (d < self.danger_distance)
        self._dd_sum += torch.where(in_danger, d, 0.0)
        self._dd_count += in_danger
        if self.keep_danger_values:
            row, typ = in_danger.nonzero(as_tuple=True)
            self._pending.append((row, typ, d[row, typ].to(torch.float32)))

        accel = (v - self._last_v) / self.time_step
        jerk = torch.linalg.vector_norm(accel - self._last_a, dim=-1) / self.time_step
        has_jerk = act & (self._steps >= 3)
        self._jerk_sum += torch.where(has_jerk, jerk, 0.0)
        self._jerk_count += has_jerk
        self._last_a = torch.where((act & (self._steps >= 2)).unsqueeze(-1), accel, self._last_a)
        self._last_v = torch.where(act2, v, self._last_v)

        finished = act & flat(done).bool()
        if not bool(finished.any()):
            return []
        time_t = None if time is None else flat(time).to(f64)
        records = self._emit(finished, flat(outcome), flat(collided_type), flat(scene_id), time_t)
        self.reset(finished)
        return records

    def _emit(
        self, finished: Tensor, outcome: Tensor, collided_type: Tensor, scene_id: Tensor, time: Tensor | None
    ) -> list[EpisodeRecord]:
        rows = finished.nonzero().squeeze(-1)
        steps = self._steps[rows].cpu().numpy()
        t_end = steps * self.time_step if time is None else time[rows].cpu().numpy()
        outc = outcome[rows].cpu().numpy()
        coll = collided_type[rows].cpu().numpy()
        scene = scene_id[rows].cpu().numpy()
        ret = self._ret[rows].cpu().numpy()
        path = self._path[rows].cpu().numpy()
        min_d = self._min_d[rows].cpu().numpy()
        danger = self._danger_steps[rows].cpu().numpy() * self.time_step
        intrusion = self._intrusion_steps[rows].cpu().numpy() * self.time_step
        dd_sum = self._dd_sum[rows].cpu().numpy()
        dd_count = self._dd_count[rows].cpu().numpy()
        jerk_sum, jerk_count = self._jerk_sum[rows].cpu().numpy(), self._jerk_count[rows].cpu().numpy()
        if self.keep_danger_values and self._pending:
            p_row, p_typ, p_val = (torch.cat(x).cpu().numpy() for x in zip(*self._pending, strict=True))
        else:
            p_row = p_typ = np.zeros(0, np.int64)
            p_val = np.zeros(0, np.float32)

        records = []
        for i, r in enumerate(rows.cpu().numpy()):
            ended = Outcome(int(outc[i]))  # a row done while still RUNNING ran out of time too
            name = ended.label if ended in (Outcome.SUCCESS, Outcome.COLLISION) else TIMEOUT
            c = int(coll[i])
            mine = p_row == r
            records.append(
                EpisodeRecord(
                    scene_id=int(scene[i]),
                    outcome=name,
                    collided_type=TYPE_NAMES[c] if name == COLLISION and c >= 0 else None,
                    time=float(t_end[i]),
                    steps=int(steps[i]),
                    discounted_return=float(ret[i]),
                    path_length=float(path[i]),
                    min_distance={t: float(min_d[i, k]) for k, t in enumerate(TYPE_NAMES)},
                    danger_time=float(danger[i]),
                    danger_sum={t: float(dd_sum[i, k]) for k, t in enumerate(TYPE_NAMES)},
                    danger_count={t: int(dd_count[i, k]) for k, t in enumerate(TYPE_NAMES)},
                    intrusion_time=float(intrusion[i]),
                    jerk=float(jerk_sum[i] / jerk_count[i]) if jerk_count[i] > 0 else math.nan,
                    danger_values={t: p_val[mine & (p_typ == k)].copy() for k, t in enumerate(TYPE_NAMES)},
                )
            )
        return records


# ------------------------------------------------------------------------------------------ aggregates
def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``successes / n`` (NaNs for n = 0)."""
    if n <= 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1.0 + z * z / n
    center = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, center - half), min(1.0, center + half)


def bootstrap_ratio_intervals(
    numerators: np.ndarray,
    weights: np.ndarray,
    *,
    n_boot: int = 2000,
    seed: int = 0,
    confidence: float = 0.95,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Percentile bootstrap over episodes of ratio statistics Σ_i y_ik / Σ_i w_ik.

    numerators, weights: ``[n, K]`` (episode i, statistic k); a plain mean of x has y = x, w = 1.
    Every statistic uses the same ``n_boot`` resamples of the n episodes drawn from ``seed``.
    Returns (value, lo, hi), each ``[K]``; NaN where the statistic is undefined (Σ w = 0), and
    resamples with Σ w = 0 are left out of the percentiles.
    """
    y = np.asarray(numerators, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    n, k = y.shape
    nan = np.full(k, math.nan)
    if n == 0:
        return nan, nan.copy(), nan.copy()
    with np.errstate(invalid="ignore", divide="ignore"):
        value = np.where(w.sum(0) > 0, y.sum(0) / w.sum(0), math.nan)
    rng = np.random.default_rng(seed)
    stats = np.empty((n_boot, k))
    block = max(1, 4_000_000 // n)  # bounds the [block, n] multiplicity matrix
    for start in range(0, n_boot, block):
        b = min(block, n_boot - start)
        idx = rng.integers(0, n, size=(b, n))
        # Multiplicity of each episode in each resample, so every statistic is one matrix product.
        mult = np.bincount((idx + n * np.arange(b)[:, None]).ravel(), minlength=b * n).reshape(b, n)
        mult = mult.astype(np.float64)
        num, den = mult @ y, mult @ w
        with np.errstate(invalid="ignore", divide="ignore"):
            stats[start:start + b] = np.where(den > 0, num / den, math.nan)
    alpha = (1.0 - confidence) / 2
    lo, hi = nan.copy(), nan.copy()
    for j in range(k):
        col = stats[:, j][~np.isnan(stats[:, j])]
        if not np.isnan(value[j]) and col.size:
            lo[j], hi[j] = np.percentile(col, [100 * alpha, 100 * (1 - alpha)])
    return value, lo, hi


def _check_weights(ws_weights: Mapping[str, float] | None) -> dict[str, float]:
    weights = asdict(WeightedScoreConfig()) if ws_weights is None else dict(ws_weights)
    unknown = set(weights) - set(TYPE_NAMES)
    if unknown:
        raise ValueError(f"ws_weights has unknown entity types {sorted(unknown)}; known: {TYPE_NAMES}")
    return {t: float(weights.get(t, 0.0)) for t in TYPE_NAMES}


def summarize(
    records: Sequence[EpisodeRecord],
    ws_weights: Mapping[str, float] | None = None,
    *,
    n_boot: int = 2000,
    seed: int = 0,
    confidence: float = 0.95,
) -> dict[str, float]:
    """Aggregate episode records into the flat metric dict described in the module docstring.

    ws_weights: per type name w_type for WS (default ``WeightedScoreConfig``'s, the paper's; types left out
    weigh 0). Rates get Wilson intervals, everything else a seeded percentile bootstrap over episodes
    (``n_boot`` resamples; 0 skips it and leaves those bounds NaN, e.g. for cheap per-batch training
    logs). Every value is a Python float (NaN where undefined).
    """
    weights = _check_weights(ws_weights)
    records = list(records)
    n = len(records)
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    out: dict[str, float] = {"episodes": float(n)}

    outcome = np.array([r.outcome for r in records], dtype=object)
    collided = np.array([r.collided_type or "" for r in records], dtype=object)
    success = (outcome == SUCCESS).astype(np.float64)
    collision = (outcome == COLLISION).astype(np.float64)
    by_type = {t: (collision > 0) & (collided == t) for t in TYPE_NAMES}

    def rate(key: str, hits: np.ndarray) -> None:
        count = int(np.sum(hits))
        lo, hi = wilson_interval(count, n, z)
        out[key], out[f"{key}_lo"], out[f"{key}_hi"] = (count / n if n else math.nan), lo, hi

    rate("SR", success)
    rate("CR", collision)
    for t in TYPE_NAMES:
        rate(f"CR_{t}", by_type[t])
    rate("timeout_rate", outcome == TIMEOUT)

    # Ratio statistics Σ y / Σ w, all bootstrapped on the same episode resamples.
    ones = np.ones(n)
    cols: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    cols["Time"] = (success * np.array([r.time for r in records], dtype=np.float64), success)
    for t in TYPE_NAMES:
        cols[f"DD_{t}"] = (np.array([r.danger_sum[t] for r in records], dtype=np.float64),
                           np.array([r.danger_count[t] for r in records], dtype=np.float64))
    cols["danger_time"] = (np.array([r.danger_time for r in records], dtype=np.float64), ones)
    cols["intrusion_time"] = (np.array([r.intrusion_time for r in records], dtype=np.float64), ones)
    penalty = sum(weights[t] * by_type[t] for t in TYPE_NAMES)
    cols["WS"] = (success - penalty, ones)
    cols["discounted_return"] = (np.array([r.discounted_return for r in records], dtype=np.float64), ones)
    cols["path_length"] = (np.array([r.path_length for r in records], dtype=np.float64), ones)
    jerk = np.array([r.jerk for r in records], dtype=np.float64)
    cols["jerk"] = (np.nan_to_num(jerk, nan=0.0), (~np.isnan(jerk)).astype(np.float64))
    for t in TYPE_NAMES:
        m = np.array([r.min_distance[t] for r in records], dtype=np.float64)
        present = np.isfinite(m)
        cols[f"min_dist_{t}"] = (np.where(present, m, 0.0), present.astype(np.float64))

    keys = list(cols)
    y = np.stack([cols[k][0] for k in keys], axis=1) if n else np.zeros((0, len(keys)))
    w = np.stack([cols[k][1] for k in keys], axis=1) if n else np.zeros((0, len(keys)))
    value, lo, hi = bootstrap_ratio_intervals(y, w, n_boot=n_boot, seed=seed, confidence=confidence)
    for j, k in enumerate(keys):
        out[k], out[f"{k}_lo"], out[f"{k}_hi"] = float(value[j]), float(lo[j]), float(hi[j])
    return out
