"""``python -m torchrl_sketch.evaluate [checkpoint=PATH] [data.root=DIR]``: Table 3 and Fig. 5.

Runs the greedy agent on the test sketches of every category (``conf/evaluate.yaml``) and writes
``table3.csv`` / ``table3.md``, ``metrics.json``, ``waypoints/*.json``, ``figures/*.png`` and
``overview.png`` into the Hydra run directory (``hydra.run.dir=DIR`` to choose it), with
``run_info.json`` recording what produced them. ``data.root`` may be any folder of
``<category>.ndjson`` files, so the agent can be scored on sketches it never saw.

Inputs: ``checkpoint`` (the agent), ``pretrained`` (the network before Double-DQN) and
``classifier.checkpoint`` (``Theta``; the key ``train_classifier`` writes to, since ``classifier``
itself names the config group).
"""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

import torchrl_sketch.config  # noqa: F401  (registers the config schemas)
from torchrl_sketch.evaluation import evaluate_agent
from torchrl_sketch.runs import repo_path, start_run

HOW_TO_PRODUCE = {
    "checkpoint": "train an agent with `python -m torchrl_sketch.train` (it writes <run dir>/checkpoints/"
    "dqn_last.pt) and pass checkpoint=<that file>",
    "pretrained": "pre-train with `python -m torchrl_sketch.pretrain` (it writes <run dir>/checkpoints/pretrain.pt)"
    " and pass pretrained=<that file>, or pretrained=null to leave the pretrained_similarity column empty",
    "classifier.checkpoint": "train it with `python -m torchrl_sketch.train_classifier classifier.checkpoint="
    "checkpoints/classifier_paper13.pt`, or pass classifier.checkpoint=null to report the classifier-phase "
    "reward as NaN",
}
"""How to produce each input file, for the error raised when it is missing."""


def input_file(cfg: DictConfig, key: str) -> Path | None:
    """The existing file named by the dotted ``key`` (relative to the repository root); ``None`` if null."""
    value = OmegaConf.select(cfg, key)
    if value in (None, ""):
        return None
    path = repo_path(str(value))
    if not path.is_file():
        raise FileNotFoundError(f"{key}={value}: no file at {path}; {HOW_TO_PRODUCE[key]}")
    return path


def evaluate(cfg: DictConfig, run_dir: Path) -> dict:
    """What the command does, for a composed config: check the inputs, record the run, evaluate."""
    checkpoint = input_file(cfg, "checkpoint")
    if checkpoint is None:
        raise ValueError(f"checkpoint must name the agent to evaluate; {HOW_TO_PRODUCE['checkpoint']}")
    pretrained, classifier = input_file(cfg, "pretrained"), input_file(cfg, "classifier.checkpoint")
    start_run(cfg, run_dir)
    return evaluate_agent(cfg, checkpoint, run_dir, classifier=classifier, pretrained=pretrained)


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    evaluate(cfg, Path(HydraConfig.get().runtime.output_dir))


if __name__ == "__main__":
    main()
