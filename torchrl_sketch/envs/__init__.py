"""The batched sketch environment (TorchRL), its observation expansion, episodes on fixed references
and a Gymnasium view.

Importing this package registers the Gymnasium id ``torchrl_sketch/Sketch-v0``.
"""

from torchrl_sketch.envs.gym_env import GYM_ID, SketchGymEnv, paper_references, register
from torchrl_sketch.envs.observation import distance_map, expand_observation, local_patch
from torchrl_sketch.envs.rollout import Episodes, run_episodes
from torchrl_sketch.envs.sketch_env import SketchEnv

register()

__all__ = [
    "Episodes",
    "GYM_ID",
    "SketchEnv",
    "SketchGymEnv",
    "distance_map",
    "expand_observation",
    "local_patch",
    "paper_references",
    "register",
    "run_episodes",
]
