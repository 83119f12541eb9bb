# The 345-category classifier (checkpoints/classifier_all.pt): every category file under the data
# root, 400 development drawings each. Trained on one CPU core (docs/classifier.md):
#   python -m torchrl_sketch.train_classifier classifier=all threads=1 classifier.checkpoint=checkpoints/classifier_all.pt
defaults:
  - schema    # types and allowed values: torchrl_sketch/config.py
  - _self_

categories: all            # every <category>.ndjson under the data root, sorted
max_per_category: null
# 10% held out (~40 per category, ~14K in all): more drawings to learn 345 categories from, still at
# least data.test_fraction so Theta never trains on a sketch the agent is tested on.
test_fraction: 0.1
checkpoint: null
model:
  channels: [32, 64, 128, 256]  # 84 -> 28 (pool) -> 14 -> 7 -> 3 -> 1 pixels
  dropout: 0.3
  input_pool: 3                 # 3x3 average pooling first: 2-pixel lines become grey 1-pixel ones at 28x28
  first_kernel: 3
  first_stride: 1
train:
  steps: 8000              # ~8 passes over the ~124K train sketches
  batch_size: 128
  lr: 3.0e-3
  weight_decay: 5.0e-4
  log_interval: 100
# Partial drawings only: on the validation split they beat every augmentation together on finished
# and on half-drawn sketches alike, and no augmentation on half-drawn ones (docs/classifier.md).
augment:
  truncate_prob: 0.3
  stroke_prefix_prob: 0.5
  max_shift: 0
  empty_prob: 0.01
  stroke_dropout: 0.0
  stroke_jitter: 0
  max_scale: 0.0
  max_rotation_deg: 0.0
eval:
  batch_size: 512
  prefix_fraction: 0.5
