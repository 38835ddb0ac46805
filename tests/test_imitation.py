"""The imitation fit (``training.imitation.fit_value_network``) in float32 and in bfloat16 autocast."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from ebcadrl.models.sarl import SARL
from ebcadrl.objectives.v_learning import VLearningLoss
from ebcadrl.training.imitation import fit_value_network


def test_fit_learns_in_both_precisions_and_bfloat16_really_runs_in_bfloat16():
    gen = torch.Generator().manual_seed(0)
    features = torch.randn(600, 5, 13, generator=gen)
    features[:, :, :6] = features[:, :1, :6]  # the robot's columns repeat in every row, as in ours
    present = torch.ones(600, 5, dtype=torch.bool)
    target = 0.5 * features[:, 0, :1] - 0.2 * features[:, 0, 4:5]  # a function of the robot's state
    keys = VLearningLoss.default_keys()
    data = TensorDict({keys.features: features, keys.present: present, keys.value_target: target}, [600])
    weights = {}
    for precision in ("float32", "bfloat16"):
        torch.manual_seed(1)
        net = SARL(13, mlp1=[32, 32], mlp2=[32, 16], attention=[32, 32], mlp3=[32, 32])
        losses = fit_value_network(net, data, keys=keys, epochs=8, lr=0.01, momentum=0.9, batch_size=50,
                                   progress=False, generator=torch.Generator().manual_seed(2),
                                   precision=precision)
        assert losses[-1] < 0.5 * losses[0], (precision, losses)
        assert all(p.dtype == torch.float32 for p in net.parameters())
        weights[precision] = torch.cat([p.detach().flatten() for p in net.parameters()])
    # same start, same batches: only the products' rounding differs
    assert not torch.equal(weights["float32"], weights["bfloat16"])
    torch.testing.assert_close(weights["bfloat16"], weights["float32"], rtol=0, atol=0.05)
