# Table 3 and Fig. 5: python -m torchrl_sketch.evaluate [checkpoint=PATH] [pretrained=PATH]
#   [classifier.checkpoint=PATH] [data.root=DIR] [eval.categories=[...]] [eval.per_category=N]
# The greedy agent (argmax Q) redraws test sketches in the Double-DQN episode of dqn/paper.yaml
# (pixel_strokes 100, total_strokes 150, Theta from the classifier in the last phase).
defaults:
  - evaluate_schema    # types and allowed values: torchrl_sketch/config.py
  - data: quickdraw
  - env: sketch
  - dqn: paper
  - expert: default
  - classifier: default   # only its checkpoint is read here (the file train_classifier writes)
  - eval: default
  - _self_

# Relative paths are relative to the repository root.
checkpoint: checkpoints/agent_dqn.pt          # the trained agent
pretrained: checkpoints/pretrained_qnet.pt    # the same network before Double-DQN; null: skip that column
classifier:
  checkpoint: checkpoints/classifier_paper13.pt  # Theta of the reward's last phase; null: that reward is NaN

seed: 0
device: cpu          # cpu | cuda
threads: 2           # torch.set_num_threads

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false
