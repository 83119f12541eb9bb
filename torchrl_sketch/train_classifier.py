"""Train the sketch classifier behind Theta: ``python -m torchrl_sketch.train_classifier [overrides]``."""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchrl_sketch.training.classifier import run_classifier_training


@hydra.main(config_path="../conf", config_name="train_classifier", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_classifier_training(cfg, Path(HydraConfig.get().runtime.output_dir))


if __name__ == "__main__":
    main()
