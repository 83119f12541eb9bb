# The paper's pipeline (Deep Robot Sketching, Table 2): classifier -> random-stroke pre-training ->
# Double-DQN. Every number of Table 2 appears once in the groups below; experiments override them.
defaults:
  - train_schema    # types and allowed values: torchrl_sketch/config.py
  - data: quickdraw
  - env: sketch
  - model: paper
  - expert: default
  - classifier: default
  - pretrain: paper
  - dqn: paper
  - eval: default
  - _self_

seed: 0
device: cpu          # cpu | cuda: where the batched environment, the networks and the replay buffer live
threads: 2           # torch threads of the learner (the collector's env runs with 1)
precision: auto      # auto | fp32 | bf16: bf16 autocast only where the hardware has native bf16 (torchrl_sketch/precision.py)
resume: false        # true: continue this run directory's last complete checkpoint (set hydra.run.dir)

# Which stages run, and what each reuses. A path skips that stage and loads the checkpoint instead.
stages:
  classifier: checkpoints/classifier_paper13.pt   # null: train it in this run
  pretrain: null                                   # null: pre-train in this run; or a checkpoint path
  dqn: true
  evaluate: false                                  # true: Table 3 and Fig. 5 of the agent into <run dir>/eval

optim:
  lr: 1.0e-6         # Double-DQN learning rate (Table 2)

collector:           # TorchRL Collector over the batched SketchEnv (Double-DQN stage)
  num_envs: 16               # parallel environments in one SketchEnv (a tensor batch, no processes)
  frames_per_batch: 128      # transitions per collector batch (num_envs x 8 steps)
  init_random_frames: 0      # the network starts pre-trained, so no purely random warm-up
  num_workers: 0             # >0: TorchRL's multi-process collector with that many worker processes

logger:
  backend: csv       # csv | tensorboard | null (none)
  log_interval: 1    # collector batches between metric rows

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
