"""``python -m torchrl_sketch.train +experiment=paper``: the paper's whole training pipeline.

Stages, each skipped when ``stages.<name>`` names an existing checkpoint:

1. the sketch classifier behind the reward Theta (shipped in ``checkpoints/``);
2. random-stroke supervised pre-training of the Q-network (section 4.2);
3. Double-DQN with the pixel and classifier rewards (Eq. 4-6);
4. evaluation of the trained agent on the test sketches (Table 3), when ``stages.evaluate``.

``learning_curve.png`` plots the greedy evaluation similarity of pre-training and Double-DQN.

Everything lands in the Hydra run directory, with ``run_info.json`` recording the resolved config,
seed, package versions, git commit, the machine and each stage's wall time (``stage_seconds``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import torchrl_sketch.config  # noqa: F401  (registers the config schemas)
from torchrl_sketch.runs import record_stage_seconds, repo_path, start_run

Result = TypeVar("Result")


def resolve_checkpoint(value) -> Path | None:
    """A stage's checkpoint setting as a path (relative paths are relative to the repository)."""
    if value in (None, False, ""):
        return None
    return repo_path(str(value))


def timed(run_dir: Path, stage: str, work: Callable[[], Result]) -> Result:
    """Run one stage and record its wall time in ``run_info.json``."""
    started = time.perf_counter()
    result = work()
    record_stage_seconds(run_dir, stage, time.perf_counter() - started)
    return result


@hydra.main(config_path="../conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> Path | None:
    from torchrl_sketch.evaluation import evaluate_agent, write_learning_curve
    from torchrl_sketch.models.classifier import check_classifier_knows
    from torchrl_sketch.training.classifier import run_classifier_training
    from torchrl_sketch.training.dqn import CHECKPOINT, run_dqn
    from torchrl_sketch.training.pretrain import run_pretraining_and_refinements

    run_dir = start_run(cfg, HydraConfig.get().runtime.output_dir)
    classifier = resolve_checkpoint(cfg.stages.classifier)
    if classifier is not None and cfg.stages.dqn:  # before pre-training, not after it
        check_classifier_knows(classifier, cfg.data.train_categories)

    classifier = classifier or timed(run_dir, "classifier", lambda: run_classifier_training(cfg, run_dir))
    pretrained = resolve_checkpoint(cfg.stages.pretrain) or timed(
        run_dir, "pretrain", lambda: run_pretraining_and_refinements(cfg, run_dir))
    print(f"pre-trained network: {pretrained}")
    agent = timed(run_dir, "dqn", lambda: run_dqn(cfg, run_dir, pretrained, classifier)) if cfg.stages.dqn else pretrained
    print(f"agent checkpoint: {agent}")
    # The last checkpoint holds every evaluation; the chosen agent may be an earlier, better one.
    last = run_dir / CHECKPOINT if cfg.stages.dqn else None
    print(f"learning curve: {write_learning_curve(run_dir / 'learning_curve.png', pretrained, last)}")
    if cfg.stages.evaluate:
        timed(run_dir, "evaluate", lambda: evaluate_agent(cfg, agent, run_dir / "eval", classifier=classifier,
                                                          pretrained=pretrained))
    return agent


if __name__ == "__main__":
    main()
