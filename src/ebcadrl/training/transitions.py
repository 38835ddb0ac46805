"""What the learner sees of an observation: robot-centric features and the presence mask."""

from __future__ import annotations

from tensordict import TensorDictBase
from torch import Tensor

from ebcadrl.models.features import robot_centric_features


def state_features(obs: TensorDictBase, entity_type: bool) -> tuple[Tensor, Tensor]:
    """Features ``[..., N, 13 | 17]`` and ``present`` ``[..., N]`` of the joint state in ``obs``.

    ``obs`` holds an env observation (the ``robot``/``entities`` sub-TensorDicts, batch ``[...]``);
    ``entity_type`` appends the 4-way type one-hot (EB-CADRL) or not (SARL, CADRL, LSTM-RL).
    """
    robot, crowd = obs["robot"], obs["entities"]
    features = robot_centric_features(
        robot["position"],
        robot["velocity"],
        robot["goal"],
        robot["radius"],
        robot["v_pref"],
        crowd["position"],
        crowd["velocity"],
        crowd["radius"],
        crowd["type"] if entity_type else None,
    )
    return features, crowd["present"]
