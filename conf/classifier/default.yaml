# Sketch classifier whose probability of the true category is Theta, the reward of the last phase of
# an episode (paper Eq. 4). The paper does not list its hyper-parameters; these train a clearly good
# 13-category classifier (94% top-1) in 14 minutes on 2 busy CPU cores (about 2-3 minutes on idle ones).
defaults:
  - schema    # types and allowed values: torchrl_sketch/config.py
  - _self_

categories: paper          # paper: the 13 of Section 5 (Theta must know the 5 test-only ones too) | all | [names]
max_per_category: null     # drawings read per category file before the train/test split (null: the whole file)
# Held out by the same key_id hash as data.test_fraction, and at least as large: a larger fraction only
# moves sketches from train to test, so Theta never trains on a sketch the agent is tested on, and
# ~80 test sketches per category (development subset) give steadier per-category figures.
test_fraction: 0.2
checkpoint: null           # where to write it, relative to the repo root; null: <run dir>/classifier.pt
model:
  channels: [16, 32, 64, 128]   # widths of the 4 conv blocks (5x5 stride 2, then 3x3), each BN + ReLU + 2x2 max pool
  dropout: 0.3                  # before the linear head
  input_pool: 1                 # average pooling of the canvas before the first convolution (1: none)
  first_kernel: 5               # the first convolution's kernel ...
  first_stride: 2               # ... and stride (the others: 3x3, stride 1)
train:
  steps: 1500              # optimizer steps (one batch each, ~46 passes over the 13 x ~320 train sketches)
  batch_size: 128
  lr: 3.0e-3               # peak of the one-cycle schedule (AdamW)
  weight_decay: 1.0e-4
  log_interval: 50         # steps between rows of train_log.csv
augment:                   # the agent is scored on canvases it is still drawing
  truncate_prob: 0.5       # fraction of training canvases that are a prefix of the retraced reference
  stroke_prefix_prob: 0.5  # of those: the first k of n strokes (k < n), else the first t of T pen moves
  max_shift: 4             # random shift in pixels per axis (the canvas margin)
  empty_prob: 0.02         # empty canvases trained towards the uniform distribution (Theta of a blank ~ 1/C)
  stroke_dropout: 0.0      # each stroke left out with this probability (never all of them)
  stroke_jitter: 0         # each stroke moved by up to this many pixels per axis
  max_scale: 0.0           # each axis scaled by a factor in [1 - max_scale, 1 + max_scale] ...
  max_rotation_deg: 0.0    # ... and the drawing rotated by up to this many degrees
eval:
  batch_size: 512
  prefix_fraction: 0.5     # prefix_accuracy: top-1 on test sketches after this fraction of their pen moves
