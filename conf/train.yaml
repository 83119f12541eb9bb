# The paper's pipeline (Deep Robot Sketching, Table 2): classifier -> random-stroke pre-training ->
# Double-DQN. Every number of Table 2 appears once in the groups below; experiments override them.
defaults:
  - data: quickdraw
  - env: sketch
  - classifier: default
  - pretrain: paper
  - dqn: paper
  - eval: default
  - _self_

seed: 0
device: cpu          # cpu | cuda: where the batched environment, the networks and the replay buffer live
threads: 2           # torch threads of the learner (the collector's env runs with 1)
resume: false        # true: continue this run directory's last complete checkpoint (set hydra.run.dir)

# Which stages run, and what each reuses. A path skips that stage and loads the checkpoint instead.
stages:
  classifier: checkpoints/classifier_paper13.pt   # null: train it in this run
  pretrain: null                                   # null: pre-train in this run; or a checkpoint path
  dqn: true
  evaluate: false                                  # true: Table 3 and Fig. 5 of the agent into <run dir>/eval

optim:
  lr: 1.0e-6         # Double-DQN learning rate (Table 2)

logger:
  backend: csv       # csv | tensorboard | "" (none)
  log_interval: 1    # collector batches between metric rows

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
