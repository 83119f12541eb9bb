# Train the sketch classifier behind Theta: python -m torchrl_sketch.train_classifier
# e.g. classifier.categories=all, classifier.checkpoint=checkpoints/classifier_paper13.pt
defaults:
  - train_classifier_schema    # types and allowed values: torchrl_sketch/config.py
  - data: quickdraw
  - classifier: default
  - _self_

seed: 0
device: cpu
threads: 2           # torch.set_num_threads

hydra:
  run:
    dir: outputs/classifier/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false
