"""Episodes in flight (``training.pending``): held per env row, released whole and in order."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from ebcadrl.training.pending import PendingEpisodes


def step(t: int, done: list[bool]) -> TensorDict:
    b = len(done)
    return TensorDict(
        {"features": torch.full((b, 2, 3), float(t)) + torch.arange(b).view(b, 1, 1) / 10,
         "next": {"done": torch.tensor(done).unsqueeze(-1), "features": torch.zeros(b, 2, 3)}},
        batch_size=[b],
    )


def test_episodes_come_out_whole_in_time_order_and_survive_a_checkpoint():
    gen = torch.Generator().manual_seed(0)
    pending = PendingEpisodes(num_rows=3, max_steps=10)
    expected: list[list[float]] = [[], [], []]  # the running episode of each row: its step ids
    released = []
    for t in range(40):
        done = (torch.rand(3, generator=gen) < 0.3).tolist()
        if t == 20:  # a checkpoint: a new object from the state continues identically
            restored = PendingEpisodes(num_rows=3, max_steps=10)
            restored.load_state_dict(pending.state_dict())
            pending = restored
        row = step(t, done)
        out = pending.add(row, row["next", "done"])
        ended = []
        for b in range(3):
            expected[b].append(t + b / 10)
            if done[b]:
                ended += expected[b]
                expected[b] = []
        if out is None:
            assert not ended
            continue
        released.append(out)
        got = out["features"][:, 0, 0]
        torch.testing.assert_close(got, torch.tensor(ended))
        assert out["next", "done"].squeeze(-1).sum() == sum(done) and bool(out["next", "done"][-1])
    assert released and pending.length.tolist() == [len(e) for e in expected]
    # the state holds the held transitions only, not the whole preallocated block behind them
    state = pending.state_dict()
    tensors = [*state["transitions"].values(), *state["template"].values()]
    stored = sum(t.untyped_storage().nbytes() for t in tensors)
    held = int(pending.length.sum()) + 1
    assert stored <= held * (2 * 2 * 3 * 4 + 1) + 64  # features and next features, float32; done
