"""Networks: the paper's Q-network (Table 1) with its TorchRL actor, and the sketch classifier behind Theta."""

from torchrl_sketch.models.classifier import (
    ClassifierReward,
    SketchClassifier,
    load_classifier,
    load_classifier_reward,
    save_classifier,
)
from torchrl_sketch.models.qnet import (
    OBSERVATION_KEYS,
    QNetwork,
    SketchQNetwork,
    agent_state,
    load_agent,
    make_qnetwork,
    make_qvalue_actor,
)

__all__ = [
    "OBSERVATION_KEYS",
    "ClassifierReward",
    "QNetwork",
    "SketchClassifier",
    "SketchQNetwork",
    "agent_state",
    "load_agent",
    "load_classifier",
    "load_classifier_reward",
    "make_qnetwork",
    "make_qvalue_actor",
    "save_classifier",
]
