# @package _global_
# The shipped agent's recipe (checkpoints/agent_dqn.pt) in one command:
#   python -m torchrl_sketch.train +experiment=shipped
# Beyond the paper: the network also sees the reference patch, the remaining ink and the time left, and
# the agent never makes a pen-up move back to where the pen has stood since the canvas last changed;
# pre-training is DAgger with the closed-loop expert, its rollouts following the mask; Double-DQN keeps
# DQfD's large-margin loss on the demonstrations' expert action and a share of demonstrations, after
# calibrating the Q-head to the expert's returns, discounts by 0.99, rewards the similarity gain over the
# whole episode and keeps its best validation checkpoint.
# Table 2's episode length, epsilon, replay size, batch, target period and strokes stay.
# Pre-training is two DAgger stages: 8 iterations mixed with the expert, then two refinement runs of 3
# iterations of the learner alone at a tenth of the learning rate (pretrain.dagger.refine). That is how
# checkpoints/pretrained_qnet.pt was made, in three commands and with a first run whose rollouts ignored
# the mask (checkpoints/README.md). From scratch on a 2-core CPU the refinements lifted Table 3 from
# 92.8 / 93.4 to 94.1 / 94.6 (shipped: 95.6 / 95.4); the whole command took 1 h 31 min (docs/results.md).
threads: 2
precision: auto
stages:
  classifier: checkpoints/classifier_paper13.pt
  pretrain: null
  dqn: true
  evaluate: true
model:
  local_reference: true
  remaining_ink: true
  time_features: true
  avoid_revisits: true      # no pen-up move back to where the pen has stood since the canvas last changed
  coordinates: false
  compile: true
pretrain:
  source: dagger
  epochs: 40000
  lr: 3.0e-4
  lr_end: 3.0e-5
  total_strokes: 150        # evaluate in the Double-DQN episode
  eval:
    interval: 5000
  dagger:
    iterations: 8
    rollouts_per_iteration: 1000
    beta_start: 1.0
    beta_decay: 0.5
    dataset_cap: 1200000
    refine:
      runs: 2               # each from the network before; iterations, epochs, rates: conf/pretrain/paper.yaml
dqn:
  pixel_strokes: 150        # the similarity gain rewards all 150 strokes: the classifier phase (Theta) pulled the
                            # validation similarity down as the margin annealed (docs/results.md, Ablations)
  max_total_strokes: 150000 # Table 2's 15e4 strokes
  updates_per_batch: 16     # one update per 8 strokes
  gamma: 0.99               # Table 2: 0.9. With 0.99 the validation similarity held its start; with 0.9 it fell
                            # 0.5-0.6 points within 10e3 strokes in each of three seeds (docs/double-dqn.md)
  warmup_frames: 2000
  n_steps: 1                # 3-step returns held the start but gained less (docs/results.md, Ablations)
  loss_function: smooth_l1  # Huber TD error: bounded gradients while the values are still being learnt
  margin:
    weight: 10.0            # DQfD's large-margin loss on the demonstrations, all along
    agent_weight: 0.0       # none on the agent's own transitions (DQfD), so TD decides there
    agent_weight_end: 0.0
    margin: 0.8
  demonstrations:
    share: 0.25
    episodes: 256
  calibration:
    enabled: true
  eval:
    interval: 10000
    sketches_per_category: 16   # validation sketches
    keep_best: true             # the agent is the best validation checkpoint
# optim.lr stays Table 2's 1e-6: at 1e-5 the similarity of the greedy agent fell from 87% to 80% within
# 80e3 strokes (TD re-ranks actions faster than the margin term can hold them).
