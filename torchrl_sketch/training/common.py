"""Pieces every training stage shares: the reference sketches it trains on and its metric logger."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig
from torchrl.record.loggers import Logger, get_logger

from torchrl_sketch.data import build_references, paper_train_drawings


def training_references(cfg: DictConfig):
    """The training set: ``data.train_size`` train-split sketches of the train categories.

    Returns the references TensorDict, the category names its ``category`` indices refer to, and
    the drawings (reference ``i`` is drawing ``i``).
    """
    categories = list(cfg.data.train_categories)
    drawings = paper_train_drawings(cfg.data.root, cfg.data.train_size, seed=cfg.data.seed,
                                    test_fraction=cfg.data.test_fraction, categories=categories)
    return build_references(drawings, categories, cfg.data.canvas_size, cfg.data.margin), categories, drawings


def make_logger(cfg: DictConfig, run_dir: Path, stage: str) -> Logger | None:
    """TorchRL's CSV (default) or TensorBoard logger writing under ``run_dir/logs/<stage>``."""
    if cfg.logger.backend is None:
        return None
    return get_logger(str(cfg.logger.backend.value), logger_name=str(run_dir / "logs"), experiment_name=stage)
