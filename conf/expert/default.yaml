# The closed-loop expert (torchrl_sketch/training/expert.py): demonstrations, DAgger labels, the
# expert_similarity column of Table 3 and `execute policy=expert`.
defaults:
  - schema    # types and allowed values: torchrl_sketch/config.py
  - _self_

min_gain: 2   # an edge of a reference stroke is still to draw while at least this many of its pixels are missing
