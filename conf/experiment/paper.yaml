# @package _global_
# The paper's pipeline with Table 2's values, which are the defaults of every config group:
# the shipped classifier (Theta), random-stroke pre-training, Double-DQN, then Table 3.
stages:
  classifier: checkpoints/classifier_paper13.pt
  pretrain: null
  dqn: true
  evaluate: true
