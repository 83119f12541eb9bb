# The Q-network of Table 1 and what it observes (torchrl_sketch/models/qnet.py).
defaults:
  - schema    # types and allowed values: torchrl_sketch/config.py
  - _self_

hidden_activation: true     # ReLU after FC 512 (the paper's "linear" read as the layer type; models/qnet.py)
local_reference: false      # true: the local stream also holds the reference's patch (beyond the paper)
remaining_ink: false        # true: reference AND NOT canvas as a channel of both streams
coordinates: false          # true: x / M and y / M planes in the global stream (CoordConv)
time_features: false        # true: share of the episode left and reward phase, fed to FC 512
avoid_revisits: false       # true: the greedy agent never makes a pen-up move back to where the pen has stood
                            # since the canvas last changed (the env's "action_mask"), so it cannot cycle
                            # without drawing; recorded in the agent checkpoint
compile: false              # torch.compile the expansion and the network (speed only; a minute of compiling first)
