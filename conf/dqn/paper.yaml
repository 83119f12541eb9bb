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
target_update: 10000        # hard target update every 10e3 strokes (environment steps), the paper's unit
warmup_frames: 0            # transitions collected before the first update (the paper gives none)
loss_function: l2           # mean squared TD error
td_weight: 1.0              # weight of the TD error in the loss (the paper: TD alone)
anchor_weight: 0.0          # weight of a loss holding every Q-value of the sampled states to the stage's start
                            # network (after calibration), so that what the stage teaches moves little else
trained_layers: all         # layers the stage updates: all | fc (convolutions frozen) | head (the last layer alone)
updates_per_batch: 128      # gradient updates per collector batch: one update per collected transition
checkpoint_interval: 2000   # gradient updates between atomic checkpoints
eval:                       # greedy redraws of evaluation sketches during training (the learning curve)
  interval: 10000           # strokes between evaluations (and at the start and the end)
  sketches_per_category: 8  # first validation sketches per paper category (data.val_fraction)
  placements: 1             # each sketch at its first N placements within one pixel (1: as it is; 5: also moved
                            # one pixel right, left, down and up; up to 9 with the diagonals), the mean over all
  keep_best: false          # true: the agent is the checkpoint with the best validation similarity (dqn_best.pt)
# DQfD (Hester et al. 2018; torchrl_sketch/training/dqfd.py), beyond the paper: all off here.
n_steps: 1                  # n-step returns (TorchRL's MultiStepTransform in the replay buffer)
margin:                     # large-margin loss on the expert's action (DQfD's J_E)
  weight: 0.0               # on demonstration samples
  agent_weight: 0.0         # on the agent's own transitions (labelled by the expert as collected), at the start,
  agent_weight_end: 0.0     # annealed linearly to this by max_total_strokes (0: TD alone decides in the end)
  margin: 0.8               # l(a_E, a) for a != a_E
demonstrations:
  share: 0.0                # share of every batch drawn from the expert's own transitions
  episodes: 256             # episodes kept in the demonstration buffer
  source: expert            # who acts in them: expert (the closed-loop expert) or lookahead (the starting agent,
  candidates: 4             # every move the best of its this many top actions by Q, each followed by the agent
                            # itself to the episode's end: one step of policy iteration, training/lookahead.py)
  files: []                 # checkpoints/demonstrations.pt of earlier runs (every run keeps its own there), joined
                            # and used instead of new episodes (episodes, source's cost skipped); they must share
                            # this run's data, model, env and source settings
  min_return_gain: 0.0      # lookahead only: the margin teaches the moves whose rollouts gained at least this much
                            # return over the agent's own choice; elsewhere its label is the agent's own move
calibration:                # before TD: every Q-value of a state shifted by one fitted offset (ranking kept),
  enabled: false            # so that Q(s, a) matches a Monte-Carlo return:
  source: expert            # expert: the expert's, for its action on its demonstrations; agent: the greedy
                            # agent's, for its own action on its own episodes (the returns TD then sees)
  ridge: 1.0                # ridge penalty of that least-squares fit
state_value:                # a separate V(s) added to every Q-value in the TD error only (dqfd.StateValue):
  enabled: false            # it learns the per-state part of TD's error, so the Q-network's ranking moves
  hidden: 256               # only where actions' returns differ; the agent is the Q-network alone
  lr: 1.0e-4                # V's learning rate (the Q-network keeps optim.lr)
  fit_steps: 0              # before TD: Adam steps regressing V + Q(s, a) on the Monte-Carlo returns of the
  fit_lr: 1.0e-3            # greedy agent's own episodes (and the demonstrations), at this learning rate
prioritized:                # prioritized replay of the agent's transitions (Schaul et al. 2016), beyond the paper:
  enabled: false            # drawn in proportion to |TD error| ** alpha, new ones at the largest priority so far;
  alpha: 0.6                # the demonstrations stay uniform
  beta: 0.4                 # importance-weight exponent at the start, annealed linearly to beta_end by
  beta_end: 1.0             # max_total_strokes
self_imitation:             # self-imitation on the agent's own finished episodes (Oh et al. 2018, as lower-bound
  share: 0.0                # Q-learning, Tang 2020), beyond the paper: this share of every batch is drawn from them,
  weight: 1.0               # each transition with its discounted return G, and weight * loss(Q(s, a), max(G, Q)) lifts
                            # Q(s, a) to what the agent once achieved from there (never lowers it)
munchausen:                 # Munchausen-DQN (Vieillard et al. 2020), beyond the paper: the target is r + alpha * clip(tau *
  alpha: 0.0                # log pi(a|s), clip, 0) + gamma * sum_a' pi(a'|s') (Q(s', a') - tau * log pi(a'|s')), pi the
  tau: 0.03                 # target network's softmax(Q / tau); alpha 0: off. The paper's alpha 0.9, tau 0.03, clip -1
  clip: -1.0                # (on rewards clipped to [-1, 1]); needs n_steps 1
guide:                      # jump-start RL (Uchendu et al. 2023, random switching), beyond the paper: the expert makes
  horizon: 0                # the first h moves of each training episode, the agent the rest, h uniform in 0..H as the
  horizon_end: 0            # episode starts; H linear from horizon to horizon_end over max_total_strokes (0, 0: off)
restart:                    # resets into the agent's own failures, beyond the paper: a training episode starts with
  share: 0.0                # this probability (0: off) from a state of a recent agent episode that ended with ink
  per_episode: 8            # left, canvas, pen and step count as they were; that many states kept of each failed
  capacity: 2000            # episode (uniform over those right after an inking move), the latest capacity in all
max_shift: 0                # random-shift augmentation (DrQ, Kostrikov et al. 2021), beyond the paper: every replayed
                            # transition moved by up to this many pixels each way, canvas, reference and pen together
                            # (envs/observation.py translated_at_random); 0: off
