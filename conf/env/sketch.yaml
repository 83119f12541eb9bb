# The batched sketch environment (torchrl_sketch.envs.SketchEnv; Sec. 4.2 and Table 2 of the paper).
# Built with hydra.utils.instantiate(cfg.env, references=..., theta=..., batch_size=B): the references come from
# the data group, theta (the classifier's probability of the sketch's category) from the classifier.
defaults:
  - schema    # types and allowed values: torchrl_sketch/config.py
  - _self_

_target_: torchrl_sketch.envs.SketchEnv
device: ${device}
pixel_strokes: ${dqn.pixel_strokes}    # steps k < pixel_strokes pay the similarity gain (Eq. 5-6)
total_strokes: ${dqn.total_strokes}    # episode length; steps after pixel_strokes pay Theta (Eq. 4)
similarity_scale: 1000.0               # alpha of Eq. 6 (Table 2: similarity scale)
step_penalty: 0.02                     # P_step of Eq. 5 (Table 2)
slow_threshold: 5                      # a move is slow if |dx| < 5 and |dy| < 5 (Sec. 4.2)
canvas_size: ${data.canvas_size}
seed: ${seed}
carry_keys: []                         # reference keys copied into observations, e.g. [expert_actions]
