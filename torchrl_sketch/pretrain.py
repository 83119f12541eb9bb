"""Random-stroke pre-training of the Q-network: ``python -m torchrl_sketch.pretrain [overrides]``.

Composes ``conf/pretrain.yaml`` and writes checkpoints and metrics into the Hydra run directory;
the final checkpoint (``checkpoints/pretrain.pt``) is what Double-DQN starts from.
"""

from __future__ import annotations

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import torchrl_sketch.config  # noqa: F401  (registers the config schemas)
from torchrl_sketch.evaluation import write_learning_curve
from torchrl_sketch.runs import start_run
from torchrl_sketch.training.pretrain import run_pretraining_and_refinements


@hydra.main(config_path="../conf", config_name="pretrain", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = start_run(cfg, HydraConfig.get().runtime.output_dir)
    checkpoint = run_pretraining_and_refinements(cfg, run_dir)
    print(f"pre-trained Q-network: {checkpoint}")
    print(f"learning curve: {write_learning_curve(run_dir / 'learning_curve.png', checkpoint, None)}")


if __name__ == "__main__":
    main()
