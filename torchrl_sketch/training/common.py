"""Pieces every training stage shares: its sketches, its expert, its periodic evaluation and its logger, and
a trained run's agent on its validation sketches, which the probes of :mod:`torchrl_sketch.evaluation` read."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.record.loggers import Logger, get_logger

from torchrl_sketch.data import (
    Drawing,
    build_references,
    drawing_to_canvas,
    first_split_drawings,
    paper_train_drawings,
    placed_references,
)
from torchrl_sketch.envs import SketchEnv, run_episodes
from torchrl_sketch.models import load_agent, make_qnetwork
from torchrl_sketch.models.qnet import SketchQNetwork
from torchrl_sketch.precision import use_bf16
from torchrl_sketch.runs import load_checkpoint
from torchrl_sketch.training.expert import SketchExpert, build_expert


def training_references(cfg: DictConfig):
    """The training set: ``data.train_size`` train-split sketches of the train categories (no validation or test one).

    Returns the references TensorDict, the category names its ``category`` indices refer to, and
    the drawings (reference ``i`` is drawing ``i``).
    """
    categories = list(cfg.data.train_categories)
    drawings = paper_train_drawings(cfg.data.root, cfg.data.train_size, seed=cfg.data.seed,
                                    test_fraction=cfg.data.test_fraction, categories=categories,
                                    val_fraction=cfg.data.val_fraction)
    return build_references(drawings, categories, cfg.data.canvas_size, cfg.data.margin), categories, drawings


def validation_drawings(cfg: DictConfig, per_category: int) -> list[Drawing]:
    """The first ``per_category`` validation sketches of each train and test category.

    Every evaluation during training (learning curves, the best checkpoint) reads these; Table 3 reads
    the test split once, at the end.
    """
    categories = [*cfg.data.train_categories, *cfg.data.test_categories]
    return first_split_drawings(cfg.data.root, categories, per_category, "validation", cfg.data.test_fraction,
                                cfg.data.val_fraction, cfg.data.limit_per_category)


def evaluation_references(cfg: DictConfig, per_category: int, placements: int = 1) -> TensorDict:
    """:func:`validation_drawings` as references, indexed in the train + test category order, at the
    first ``placements`` placements within one pixel (:func:`torchrl_sketch.data.placed_references`)."""
    categories = [*cfg.data.train_categories, *cfg.data.test_categories]
    references = build_references(validation_drawings(cfg, per_category), categories, cfg.data.canvas_size, cfg.data.margin)
    return placed_references(references, placements, cfg.data.canvas_size)


def run_agent(agent_path, per_category: int | None = None):
    """An agent checkpoint's run config, its greedy actor as the run acted (precision, revisit mask), and
    the run's validation sketches, ``per_category`` of each (default: as many as its periodic evaluation's)."""
    checkpoint = load_checkpoint(agent_path)
    cfg = OmegaConf.create(checkpoint["config"])
    actor = load_agent(agent_path, bf16=use_bf16(cfg), avoid_revisits=bool(checkpoint.get("avoid_revisits", False)))
    per_category = int(cfg.dqn.eval.sketches_per_category) if per_category is None else per_category
    return cfg, actor, evaluation_references(cfg, per_category)


def starting_network(cfg: DictConfig, checkpoint: Path | None, device) -> SketchQNetwork:
    """The Q-network a training stage starts from, in training mode: ``checkpoint``'s (a pre-training
    or agent checkpoint: its architecture and weights), or without one a fresh network as ``model``
    configures it; bf16 and ``torch.compile`` as ``precision`` and ``model.compile`` say."""
    bf16, compile = use_bf16(cfg), bool(cfg.model.compile)
    if checkpoint is None:
        return SketchQNetwork(make_qnetwork(cfg.model, cfg.env), bf16=bf16, compile=compile).to(device)
    return load_agent(checkpoint, device, bf16=bf16, compile=compile).module[0].module.train()


def make_expert(cfg: DictConfig, references: TensorDict, drawings) -> SketchExpert:
    """The closed-loop expert of ``references`` (built from ``drawings``) for the episode of ``conf/env``."""
    strokes = [drawing_to_canvas(drawing, cfg.data.canvas_size, cfg.data.margin) for drawing in drawings]
    return build_expert(references, strokes, int(cfg.env.total_strokes), int(cfg.expert.min_gain), cfg.data.canvas_size)


def greedy_similarity(cfg: DictConfig, policy: TensorDictModuleBase, references: TensorDict, total_strokes: int) -> dict[str, float]:
    """Mean similarity (and 1 - MSE, the share of pen-up loops with ink left and of drawings left
    unfinished) of ``policy`` redrawing each reference once in ``total_strokes`` moves."""
    env = SketchEnv(references, batch_size=len(references), device=cfg.device, pixel_strokes=total_strokes,
                    total_strokes=total_strokes)
    episodes = run_episodes(env, policy)
    return {"eval/similarity": float(episodes.similarity.mean()), "eval/mse_similarity": float(episodes.mse_similarity.mean()),
            "eval/pen_up_loops": float(episodes.pen_up_loop.float().mean()),
            "eval/unfinished": float(episodes.unfinished.float().mean())}


def make_logger(cfg: DictConfig, run_dir: Path, stage: str) -> Logger | None:
    """TorchRL's CSV (default) or TensorBoard logger writing under ``run_dir/logs/<stage>``."""
    if cfg.logger.backend is None:
        return None
    return get_logger(str(cfg.logger.backend.value), logger_name=str(run_dir / "logs"), experiment_name=stage)


def log_metrics(logger: Logger | None, metrics: dict[str, float], step: int) -> None:
    """Log a row of metrics when a logger is configured."""
    if logger is not None:
        logger.log_metrics(metrics, step=step)
