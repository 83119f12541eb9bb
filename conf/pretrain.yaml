# Random-stroke pre-training alone: python -m torchrl_sketch.pretrain [pretrain.epochs=...]
defaults:
  - data: quickdraw
  - pretrain: paper
  - _self_

seed: 0
device: cpu          # cpu | cuda
threads: 2           # torch.set_num_threads of the learner
resume: false        # true: continue this run directory's last complete checkpoint (set hydra.run.dir)

logger:
  backend: csv       # csv | tensorboard | "" (none)

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false
