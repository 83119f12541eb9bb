"""The batched sketch environment (TorchRL), its observation expansion, episodes on fixed references
and its Gymnasium views (one pen, and a native vector env of many).

The Gymnasium id ``torchrl_sketch/Sketch-v0`` is registered by ``import torchrl_sketch``.
"""

from torchrl_sketch import GYM_ID
from torchrl_sketch.envs.gym_env import SketchGymEnv, batched_env, paper_references
from torchrl_sketch.envs.observation import distance_map, expand_observation, local_patch
from torchrl_sketch.envs.rollout import Episodes, run_episodes
from torchrl_sketch.envs.sketch_env import EpisodeState, SketchEnv
from torchrl_sketch.envs.vector_env import SketchVectorEnv

__all__ = [
    "GYM_ID",
    "EpisodeState",
    "Episodes",
    "SketchEnv",
    "SketchGymEnv",
    "SketchVectorEnv",
    "batched_env",
    "distance_map",
    "expand_observation",
    "local_patch",
    "paper_references",
    "run_episodes",
]
