"""torchrl-sketch: Deep Robot Sketching (Fernandez-Fernandez, Victores, Balaguer) on TorchRL.

Data flows through the sub-packages in this order: ``data`` (Quick, Draw! files -> rasterised
references) -> ``envs`` (the batched ``SketchEnv``) -> ``models`` (Q-network, classifier) ->
``training`` (random-stroke pre-training, Double-DQN) -> ``evaluation`` -> ``robot`` (gridmap, IK,
SAPIEN execution). ``canvas`` holds the geometry all of them share.

Importing the package registers the Gymnasium id ``torchrl_sketch/Sketch-v0`` (as ``ale_py`` does for
its games), so ``gymnasium.register_envs(torchrl_sketch)`` followed by ``gymnasium.make(GYM_ID)`` or
``gymnasium.make_vec(GYM_ID, num_envs=N)`` works; the entry points are imported only when an
environment is made.
"""

import gymnasium as _gymnasium

__version__ = "0.1.0"

GYM_ID = "torchrl_sketch/Sketch-v0"
"""Gymnasium id: one pen (``torchrl_sketch.envs.gym_env.SketchGymEnv``) or, through ``make_vec``, one
batched environment of ``num_envs`` pens (``torchrl_sketch.envs.vector_env.SketchVectorEnv``)."""

if GYM_ID not in _gymnasium.registry:
    _gymnasium.register(
        id=GYM_ID,
        entry_point="torchrl_sketch.envs.gym_env:SketchGymEnv",
        vector_entry_point="torchrl_sketch.envs.vector_env:SketchVectorEnv",
    )
