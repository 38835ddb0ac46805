"""What the learner sees of an env step: robot-centric features, the presence mask, and the transition
laid out under the loss's keys."""

from __future__ import annotations

from tensordict import TensorDict, TensorDictBase
from torch import Tensor

from ebcadrl.models.features import robot_centric_features
from ebcadrl.objectives.v_learning import VLearningLoss, make_transitions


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


def transitions_from_step(
    td: TensorDictBase, entity_type: bool, keys: VLearningLoss._AcceptedKeys
) -> TensorDict:
    """The learner's view of batched env steps ``td`` (batch ``[...]``), laid out under ``keys`` (the
    loss's ``tensor_keys``, see ``make_transitions``): the features of s_t and s_{t+1}, the reward and
    the done flags."""
    nxt = td["next"]
    return make_transitions(
        keys,
        state_features(td, entity_type),
        state_features(nxt, entity_type),
        reward=nxt["reward"],
        terminated=nxt["terminated"],
        truncated=nxt["truncated"],
        done=nxt["done"],
    )
