"""Train the sketch classifier behind Theta: ``python -m torchrl_sketch.train_classifier [overrides]``."""

from __future__ import annotations

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import torchrl_sketch.config  # noqa: F401  (registers the config schemas)
from torchrl_sketch.runs import start_run
from torchrl_sketch.training.classifier import run_classifier_training


@hydra.main(config_path="../conf", config_name="train_classifier", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = start_run(cfg, HydraConfig.get().runtime.output_dir)
    run_classifier_training(cfg, run_dir)


if __name__ == "__main__":
    main()
