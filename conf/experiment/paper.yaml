# @package _global_
# The paper's pipeline, literally: Table 1's network, Table 2's values, random-stroke pre-training,
# Double-DQN with the classifier reward, then Table 3. Every value the result depends on is pinned
# here, so a change of a group default never changes "paper". Decisions the paper leaves open are
# docs/paper.md's (canvas geometry, line model, similarity, reward phases, what an epoch is).
precision: auto            # bf16 autocast where the hardware has native bf16, else fp32
stages:
  classifier: checkpoints/classifier_paper13.pt   # Theta (Quick, Stat!'s classifier is not published)
  pretrain: null
  dqn: true
  evaluate: true
data:
  canvas_size: 84
  train_size: 2800          # Table 2: 3000; the development subset holds 2872 once test and validation are out
  train_categories: [book, hammer, chair, fan, mountain, flower, bus, whale]
  test_categories: [wine bottle, dog, triangle, sun, The Mona Lisa]
env:
  similarity_scale: 1000.0
  step_penalty: 0.02
  slow_threshold: 5
model:                      # Table 1, the paper's two streams, no time input
  hidden_activation: true
  local_reference: false
  remaining_ink: false
  coordinates: false
  time_features: false
pretrain:
  source: random_strokes
  epochs: 60000
  batch_size: 128
  lr: 1.0e-5
  lr_end: 1.0e-5
  max_strokes: 100
  total_strokes: 100
dqn:
  pixel_strokes: 100
  total_strokes: 150
  max_total_strokes: 150000
  gamma: 0.9
  epsilon: 0.1
  buffer_size: 10000
  batch_size: 128
  target_update: 10000      # strokes
  warmup_frames: 0
  loss_function: l2
  updates_per_batch: 128    # one update per stroke
  n_steps: 1
  margin:
    weight: 0.0
  demonstrations:
    share: 0.0
  calibration:
    enabled: false
optim:
  lr: 1.0e-6
collector:
  num_envs: 16
  frames_per_batch: 128
  init_random_frames: 0
