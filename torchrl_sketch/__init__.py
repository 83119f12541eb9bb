"""torchrl-sketch: Deep Robot Sketching (Fernandez-Fernandez, Victores, Balaguer) on TorchRL.

Data flows through the sub-packages in this order: ``data`` (Quick, Draw! files -> rasterised
references) -> ``envs`` (the batched ``SketchEnv``) -> ``models`` (Q-network, classifier) ->
``training`` (random-stroke pre-training, Double-DQN) -> ``evaluation`` -> ``robot`` (gridmap, IK,
SAPIEN execution). ``canvas`` holds the geometry all of them share.
"""

__version__ = "0.1.0"
