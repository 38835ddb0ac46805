"""Value networks (CADRL, LSTM-RL, SARL / EB-CADRL), their robot-centric features and weight loading."""

from ebcadrl.models.cadrl import CADRL
from ebcadrl.models.factory import MODEL_NAMES, ModelConfig, build_value_network
from ebcadrl.models.features import (
    ENTITY_FEATURES,
    ROBOT_FEATURES,
    TYPED_ENTITY_FEATURES,
    robot_centric_features,
)
from ebcadrl.models.lstm_rl import LSTMRL
from ebcadrl.models.release import load_release_checkpoint, load_value_network_weights
from ebcadrl.models.sarl import SARL

__all__ = [
    "CADRL",
    "ENTITY_FEATURES",
    "LSTMRL",
    "MODEL_NAMES",
    "ROBOT_FEATURES",
    "SARL",
    "TYPED_ENTITY_FEATURES",
    "ModelConfig",
    "build_value_network",
    "load_release_checkpoint",
    "load_value_network_weights",
    "robot_centric_features",
]
