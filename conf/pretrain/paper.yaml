# Random-stroke supervised pre-training of the Q-network (Section 4.2, Table 2 "Pre-training").
defaults:
  - schema    # types and allowed values: torchrl_sketch/config.py
  - _self_

source: random_strokes      # random_strokes (the paper) | expert: the expert's demonstrations | dagger
init: null                  # a checkpoint whose network (architecture and weights) training starts from: fine-tuning
epochs: 60000               # 60e3 epochs; one epoch = one Adam step on batch_size samples
batch_size: 128
lr: 1.0e-5
lr_end: ${.lr}              # cosine decay to this rate over the epochs (equal to lr: constant, as in the paper)
max_strokes: 100            # strokes (agent moves) per random reference: uniform in 1..max_strokes
total_strokes: 100          # moves of the greedy evaluation rollout on real sketches
references_per_refresh: 128 # random references per sample pool (about max_strokes / 2 samples each)
refresh_every: 50           # epochs served by one pool: 50 x 128 samples ~ one pass over the pool
style:                      # what random references look like (torchrl_sketch.training.random_strokes.StrokeStyle)
  lift_probability: 0.05    # per pen-down move: lift the pen and jump to a random point
  turn_probability: 0.3     # per pen-down move: new direction instead of repeating the last move
  long_move_bias: 2.0       # new moves drawn with weight max(|dx|, |dy|) ** long_move_bias
max_shift: 0                # random-shift augmentation, beyond the paper: every sample moved by up to this many pixels
                            # each way, canvas, reference and pen together, its action the same (dqn.max_shift); 0: off
log_interval: 100           # epochs between train/* metric rows
checkpoint_interval: 1000   # epochs between atomic resumable checkpoints
progress: true              # tqdm progress bar
eval:
  interval: 5000            # epochs between evaluations (and at the end)
  heldout_references: 128   # fixed held-out random references (own seed stream) for action accuracy
  sketches_per_category: 8  # first validation sketches per paper category for the greedy rollout (data.val_fraction)
  placements: 1             # each at its first N placements within one pixel, as dqn.eval.placements
dagger:                     # source=dagger (training/dagger.py); epochs are spread evenly over the iterations
  iterations: 8
  rollouts_per_iteration: 1000  # train sketches the learner redraws per iteration (one episode of env.total_strokes each)
  beta_start: 1.0           # iteration i takes the expert's action with probability beta_start * beta_decay ** i
  beta_decay: 0.5
  dataset_cap: 1200000      # aggregated samples kept (the oldest dropped); ~0.9 kB each
  refine:                   # further DAgger runs after the first, run k from run k-1's network (pretrain.init):
    runs: 0                 # the learner alone (beta 0), a fresh dataset, seed + k - 1, its own cosine schedule
    iterations: 3
    epochs: 12000
    lr: 5.0e-5
    lr_end: 5.0e-6
