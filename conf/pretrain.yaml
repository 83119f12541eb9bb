# Random-stroke pre-training alone: python -m torchrl_sketch.pretrain [pretrain.epochs=...]
defaults:
  - pretrain_schema    # types and allowed values: torchrl_sketch/config.py
  - data: quickdraw
  - env: sketch        # the episode the pre-trained agent is evaluated in
  - model: paper
  - expert: default
  - pretrain: paper
  - dqn: paper         # the episode's pixel and classifier phases (env interpolates them)
  - _self_

seed: 0
device: cpu          # cpu | cuda
threads: 2           # torch.set_num_threads of the learner
precision: auto      # auto | fp32 | bf16: bf16 autocast only where the hardware has native bf16 (torchrl_sketch/precision.py)
resume: false        # true: continue this run directory's last complete checkpoint (set hydra.run.dir)

logger:
  backend: csv       # csv | tensorboard | null (none)

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false
