"""Train the sketch classifier behind Theta: ``python -m torchrl_sketch.train_classifier [overrides]``."""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_sketch.runs import record_run, seed_everything
from torchrl_sketch.training.classifier import run_classifier_training


@hydra.main(config_path="../conf", config_name="train_classifier", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    seed_everything(cfg.seed)
    record_run(run_dir, OmegaConf.to_container(cfg, resolve=True), cfg.seed)
    run_classifier_training(cfg, run_dir)


if __name__ == "__main__":
    main()
