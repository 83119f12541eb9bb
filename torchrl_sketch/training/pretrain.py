"""Supervised pre-training of the Q-network on random-stroke references (Section 4.2, Table 2).

The Q-network's 242 outputs are trained as logits of the ground-truth action with categorical
cross-entropy, so Double-DQN starts from a network whose argmax already continues strokes.

What an epoch is. Table 2 gives "60e3 epochs" with "1-100 strokes per epoch" and batch 128; we take
one epoch to be one Adam step on a batch of ``batch_size`` samples, each sample an (observation,
action) pair of a random reference with ``n ~ U(1..max_strokes)`` strokes. Samples come from a pool
of ``references_per_refresh`` fresh references (about ``max_strokes / 2`` samples each), redrawn every
``refresh_every`` epochs; the defaults (128 references, every 50 epochs) draw about as many samples
as the 50 batches consume, so the data is effectively always fresh.

``pretrain.source=expert`` replaces the random references by demonstrations: the expert tracer
(:mod:`torchrl_sketch.training.expert`) redrawing ``references_per_refresh`` sketches of the
Double-DQN train set per pool. This is not the paper's pre-training; it is the same supervised loss
on the real sketch distribution, and the ceiling the random strokes are compared against.

Reproducibility and resumption. Pool ``r`` and the batch indices drawn from it come from a generator
seeded by ``(seed, r)`` alone, so a run resumed from a checkpoint at any epoch sees exactly the
batches the uninterrupted run would have seen and ends with the same weights.

Outputs in the run directory: ``checkpoints/pretrain_last.pt`` (every ``checkpoint_interval`` epochs,
for resumption), ``checkpoints/pretrain.pt`` (the final network Double-DQN starts from), both written
atomically and holding ``"qnet"`` (:class:`QNetwork` state), ``"actor"`` (the same weights as a
:func:`make_qvalue_actor` state dict), ``"optimizer"``, ``"epoch"``, ``"config"`` and ``"metrics"``, and the metrics (``train/*``, ``eval/*``) through a TorchRL logger (CSV by default).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.record.loggers import Logger
from tqdm import tqdm

from torchrl_sketch.data import build_references, paper_test_drawings
from torchrl_sketch.envs import SketchEnv, run_episodes
from torchrl_sketch.config import to_container
from torchrl_sketch.models.qnet import OBSERVATION_KEYS, SketchQNetwork, make_qnetwork, make_qvalue_actor
from torchrl_sketch.runs import load_checkpoint, save_checkpoint
from torchrl_sketch.training.common import make_logger, training_references
from torchrl_sketch.training.expert import expert_samples, with_expert_actions
from torchrl_sketch.training.random_strokes import StrokeStyle, random_stroke_samples

LAST_CHECKPOINT = "checkpoints/pretrain_last.pt"
FINAL_CHECKPOINT = "checkpoints/pretrain.pt"

_POOL_STREAM, _HELDOUT_STREAM = 0, 1


def _generator(seed: int, stream: int, index: int = 0) -> torch.Generator:
    """An independent generator per ``(seed, stream, index)``: pools, held-out set, evaluation."""
    state = np.random.SeedSequence([seed, stream, index]).generate_state(2, dtype=np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


def stroke_style(cfg: DictConfig) -> StrokeStyle:
    """The random-reference style of ``pretrain.style``."""
    return StrokeStyle(**OmegaConf.to_container(cfg.pretrain.style, resolve=True))


def supervised_loss(network: SketchQNetwork, batch: TensorDict) -> tuple[torch.Tensor, torch.Tensor]:
    """Cross-entropy of the target actions and the number of correct argmax predictions."""
    logits = network(*(batch[key] for key in OBSERVATION_KEYS))
    target = batch["action"]
    return F.cross_entropy(logits, target), (logits.argmax(-1) == target).sum()


@torch.no_grad()
def action_accuracy(network: SketchQNetwork, samples: TensorDict, chunk: int = 512) -> dict[str, float]:
    """Mean cross-entropy and argmax accuracy over ``samples`` (held-out random strokes)."""
    loss, correct = 0.0, 0
    for start in range(0, len(samples), chunk):
        part = samples[start : start + chunk]
        part_loss, part_correct = supervised_loss(network, part)
        loss += float(part_loss) * len(part)
        correct += int(part_correct)
    return {"loss": loss / len(samples), "accuracy": correct / len(samples)}


def evaluation_references(cfg: DictConfig) -> tuple[TensorDict, list[str]]:
    """The first ``pretrain.eval.sketches_per_category`` test sketches of each of the 13 paper categories."""
    per_category = int(cfg.pretrain.eval.sketches_per_category)
    categories = [*cfg.data.train_categories, *cfg.data.test_categories]
    test_sets = paper_test_drawings(
        cfg.data.root, limit_per_category=int(cfg.pretrain.eval.read_per_category), test_fraction=cfg.data.test_fraction
    )
    drawings = [drawing for category in categories for drawing in test_sets[category][:per_category]]
    return build_references(drawings, categories, cfg.data.canvas_size, cfg.data.margin), categories


def _log(logger: Logger | None, metrics: dict[str, float], step: int) -> None:
    if logger is not None:
        logger.log_metrics(metrics, step=step)


def evaluate(cfg: DictConfig, network: SketchQNetwork, heldout: TensorDict, references: TensorDict) -> dict[str, float]:
    """Held-out random-stroke action accuracy and the greedy agent's similarity on real test sketches (each once)."""
    network.eval()
    heldout_metrics = action_accuracy(network, heldout)
    total = int(cfg.pretrain.total_strokes)
    env = SketchEnv(references, batch_size=len(references), device=cfg.device, pixel_strokes=total, total_strokes=total)
    episodes = run_episodes(env, make_qvalue_actor(network.qnet, device=cfg.device, bf16=network.bf16))
    network.train()
    return {
        "eval/heldout_loss": heldout_metrics["loss"],
        "eval/heldout_accuracy": heldout_metrics["accuracy"],
        "eval/similarity": float(episodes.similarity.mean()),
        "eval/mse_similarity": float(episodes.mse_similarity.mean()),
    }


def demonstration_references(cfg: DictConfig) -> TensorDict:
    """The Double-DQN train sketches with the expert's plans, for ``pretrain.source=expert``."""
    references, _, drawings = training_references(cfg)
    return with_expert_actions(references, drawings, int(cfg.pretrain.total_strokes), cfg.data.canvas_size).to(cfg.device)


def _pool(cfg: DictConfig, index: int, style: StrokeStyle, demonstrations: TensorDict | None) -> tuple[TensorDict, torch.Tensor]:
    """Pool ``index`` of fresh samples and the batch indices of the epochs it serves."""
    pretrain = cfg.pretrain
    generator = _generator(int(cfg.seed), _POOL_STREAM, index)
    count = int(pretrain.references_per_refresh)
    if demonstrations is None:
        samples = random_stroke_samples(count, generator, int(pretrain.max_strokes), style, device=cfg.device)
    else:
        chosen = torch.randint(len(demonstrations), (count,), generator=generator)
        samples = expert_samples(demonstrations[chosen.to(demonstrations.device)], int(pretrain.total_strokes))
    batches = torch.randint(len(samples), (int(pretrain.refresh_every), int(pretrain.batch_size)), generator=generator)
    return samples, batches


def run_pretraining(cfg: DictConfig, run_dir: Path) -> Path:
    """Pre-train the Q-network as configured in ``cfg.pretrain``; returns the final checkpoint's path.

    With ``cfg.resume`` the run continues from ``run_dir``'s last complete checkpoint (and returns at
    once if the final checkpoint is already there).
    """
    run_dir = Path(run_dir)
    pretrain = cfg.pretrain
    final_path, last_path = run_dir / FINAL_CHECKPOINT, run_dir / LAST_CHECKPOINT
    if cfg.resume and final_path.is_file():
        return final_path
    torch.set_num_threads(int(cfg.threads))
    torch.manual_seed(int(cfg.seed))
    device = torch.device(cfg.device)
    style = stroke_style(cfg)

    network = SketchQNetwork(make_qnetwork(cfg.model, cfg.env), bf16=bool(pretrain.bf16)).to(device)
    # The fused kernel updates all 10 parameter tensors in one pass: ~6x faster than the default on CPU.
    optimizer = torch.optim.Adam(network.parameters(), lr=float(pretrain.lr), fused=True)
    start_epoch, metrics = 0, {}
    if cfg.resume and last_path.is_file():
        payload = load_checkpoint(last_path, device)
        network.qnet.load_state_dict(payload["qnet"])
        optimizer.load_state_dict(payload["optimizer"])
        start_epoch, metrics = int(payload["epoch"]), dict(payload["metrics"])

    heldout = random_stroke_samples(
        int(pretrain.eval.heldout_references),
        _generator(int(cfg.seed), _HELDOUT_STREAM),
        int(pretrain.max_strokes),
        style,
        device=device,
    )
    references, _ = evaluation_references(cfg)
    if pretrain.source not in ("random_strokes", "expert"):
        raise ValueError(f"pretrain.source must be 'random_strokes' or 'expert', got {pretrain.source!r}")
    demonstrations = demonstration_references(cfg) if pretrain.source == "expert" else None
    logger = make_logger(cfg, run_dir, "pretrain")

    def checkpoint(path: Path, epoch: int) -> None:
        save_checkpoint(
            path,
            {
                "qnet": network.qnet.state_dict(),
                "actor": make_qvalue_actor(network.qnet, device=device).state_dict(),
                "network": dict(network.qnet.options),
                "optimizer": optimizer.state_dict(),
                "epoch": epoch,
                "config": to_container(cfg),
                "metrics": metrics,
            },
        )

    epochs = int(pretrain.epochs)
    refresh_every = int(pretrain.refresh_every)
    samples, batches, pool_index = None, None, -1
    running_loss, running_correct, running_count, tic = 0.0, 0, 0, time.perf_counter()
    progress = tqdm(range(start_epoch, epochs), initial=start_epoch, total=epochs, desc="pretrain", disable=not pretrain.progress)
    for epoch in progress:
        if epoch // refresh_every != pool_index:
            pool_index = epoch // refresh_every
            samples, batches = _pool(cfg, pool_index, style, demonstrations)
        batch = samples[batches[epoch % refresh_every].to(samples.device)]
        loss, correct = supervised_loss(network, batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

        running_loss += float(loss.detach())
        running_correct += int(correct)
        running_count += len(batch)
        done = epoch + 1
        if done % int(pretrain.log_interval) == 0 or done == epochs:
            elapsed = time.perf_counter() - tic
            row = {
                "train/loss": running_loss * len(batch) / running_count,
                "train/accuracy": running_correct / running_count,
                "time/updates_per_s": running_count / len(batch) / elapsed,
            }
            metrics.update(row)
            _log(logger, row, done)
            progress.set_postfix(loss=f"{row['train/loss']:.3f}", acc=f"{row['train/accuracy']:.3f}")
            running_loss, running_correct, running_count, tic = 0.0, 0, 0, time.perf_counter()
        if done % int(pretrain.eval.interval) == 0 or done == epochs:
            row = evaluate(cfg, network, heldout, references)
            metrics.update(row)
            _log(logger, row, done)
            progress.write(f"epoch {done}: " + ", ".join(f"{key} {value:.4f}" for key, value in row.items()))
        if done % int(pretrain.checkpoint_interval) == 0 and done < epochs:
            checkpoint(last_path, done)
    metrics["epochs"] = epochs
    checkpoint(final_path, epochs)
    return final_path
