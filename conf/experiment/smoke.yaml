# @package _global_
# The whole pipeline at toy size (pre-training, Double-DQN, evaluation): finishes in about a minute
# on 2 CPU cores. Only sizes change; the algorithm and its other settings stay the paper's.
threads: 1
precision: auto
data:
  train_size: 16
pretrain:
  epochs: 40
  batch_size: 16
  references_per_refresh: 8
  refresh_every: 10
  max_strokes: 20
  log_interval: 10
  checkpoint_interval: 20
  progress: false
  eval:
    interval: 40
    heldout_references: 8
    sketches_per_category: 1
collector:
  num_envs: 4
  frames_per_batch: 32
dqn:
  pixel_strokes: 12
  total_strokes: 16
  max_total_strokes: 256
  buffer_size: 256
  batch_size: 16
  target_update: 20
  updates_per_batch: 4
  checkpoint_interval: 16
  eval:
    interval: 128
    sketches_per_category: 1
eval:
  categories: [book, whale, dog]
  per_category: 2
stages:
  evaluate: true
