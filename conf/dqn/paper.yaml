# Double Q-learning stage, Table 2 of the paper (the learning rate is optim.lr at the top level).
defaults:
  - schema    # types and allowed values: torchrl_sketch/config.py
  - _self_

pixel_strokes: 100          # steps rewarded by the pixel similarity (Eq. 5-6)
total_strokes: 150          # steps per episode; steps >= pixel_strokes are rewarded by Theta (Eq. 4)
max_total_strokes: 150000   # 15e4 environment steps (strokes) of training in total
gamma: 0.9
epsilon: 0.1                # epsilon-greedy exploration, constant
buffer_size: 10000          # 10e3 transitions
batch_size: 128
target_update: 10000        # hard target update every 10e3 gradient updates
loss_function: l2           # mean squared TD error
prioritized: false          # prioritized experience replay (alpha 0.6, beta 0.4) instead of uniform
updates_per_batch: 128      # gradient updates per collector batch: one update per collected transition
bf16: false                 # run the Q-network under bfloat16 autocast (see python -m torchrl_sketch.bench learner)
checkpoint_interval: 2000   # gradient updates between atomic checkpoints
