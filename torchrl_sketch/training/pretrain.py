"""Supervised pre-training of the Q-network (Section 4.2, Table 2), from one of three sources.

The Q-network's 242 outputs are trained as logits of a target action with categorical
cross-entropy, so Double-DQN starts from a network whose argmax already draws. ``pretrain.source``
says where the (observation, action) pairs come from:

* ``random_strokes`` (the paper): canvases left by ``n ~ U(1..max_strokes)`` random agent moves,
  each step paired with the move that continues it (:mod:`torchrl_sketch.training.random_strokes`);
* ``expert``: the closed-loop expert (:mod:`torchrl_sketch.training.expert`) redrawing sketches of
  the Double-DQN train set from a blank canvas;
* ``dagger``: DAgger (:mod:`torchrl_sketch.training.dagger`): the learner's own rollouts, mixed with
  the expert, every state labelled with the expert's action, aggregated over iterations.

What an epoch is. Table 2 gives "60e3 epochs" with "1-100 strokes per epoch" and batch 128; we take
one epoch to be one Adam step on a batch of ``batch_size`` samples. Epochs come in blocks of
``refresh_every``: each block draws its batches from one *pool*, fresh samples for the first two
sources (``references_per_refresh`` references; the defaults draw about as many samples as the
block consumes), the aggregated set of the current iteration for DAgger (its ``iterations`` start
at evenly spaced blocks).

Reproducibility and resumption. Pool ``r``, the batch indices drawn from it and DAgger's rollouts
come from generators seeded by ``(seed, stream, r)`` alone, and DAgger's samples are kept on disk,
so a run resumed from a checkpoint at any epoch sees exactly the batches the uninterrupted run
would have seen and ends with the same weights.

Outputs in the run directory: ``checkpoints/pretrain_last.pt`` (every ``checkpoint_interval`` epochs
and after every DAgger iteration, for resumption), ``checkpoints/pretrain.pt`` (the final network
Double-DQN starts from), both written atomically and holding ``"actor"`` (the network as a
:func:`make_qvalue_actor` state dict) with ``"network"`` (its options), ``"qnet"``, ``"optimizer"``,
``"epoch"``, ``"config"``, ``"metrics"`` (the latest figures) and ``"history"`` (every evaluation, the
learning curve); the metrics (``train/*``, ``eval/*``, ``dagger/*``) through a TorchRL logger (CSV by
default).
"""

from __future__ import annotations

import copy
import math
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.record.loggers import Logger
from tqdm import tqdm

from torchrl_sketch.config import PretrainSource, to_container
from torchrl_sketch.envs.observation import translated_at_random
from torchrl_sketch.models.qnet import (
    OBSERVATION_KEYS,
    SketchQNetwork,
    agent_state,
    make_qvalue_actor,
)
from torchrl_sketch.runs import load_checkpoint, repo_path, save_checkpoint
from torchrl_sketch.training.common import (
    evaluation_references,
    greedy_similarity,
    log_metrics,
    make_expert,
    make_logger,
    starting_network,
    training_references,
)
from torchrl_sketch.training.dagger import AggregatedDataset, beta, dagger_rollout
from torchrl_sketch.training.expert import expert_samples
from torchrl_sketch.training.random_strokes import (
    StrokeStyle,
    draw_random_references,
    random_stroke_samples,
    supervised_samples,
)

LAST_CHECKPOINT = "checkpoints/pretrain_last.pt"
FINAL_CHECKPOINT = "checkpoints/pretrain.pt"

_POOL_STREAM, _HELDOUT_STREAM, _ROLLOUT_STREAM, _SHIFT_STREAM = 0, 1, 2, 3


def _generator(seed: int, stream: int, index: int = 0) -> torch.Generator:
    """An independent generator per ``(seed, stream, index)``: pools, held-out set, rollouts, shifts."""
    state = np.random.SeedSequence([seed, stream, index]).generate_state(2, dtype=np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


def stroke_style(cfg: DictConfig) -> StrokeStyle:
    """The random-reference style of ``pretrain.style``."""
    return StrokeStyle(**OmegaConf.to_container(cfg.pretrain.style, resolve=True))


def learning_rate(cfg: DictConfig, epoch: int) -> float:
    """Cosine decay from ``pretrain.lr`` to ``pretrain.lr_end`` over the epochs (constant when they are equal)."""
    start, end, epochs = float(cfg.pretrain.lr), float(cfg.pretrain.lr_end), int(cfg.pretrain.epochs)
    return end + 0.5 * (start - end) * (1.0 + math.cos(math.pi * epoch / epochs))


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


class SamplePools:
    """The pool each block of ``refresh_every`` epochs draws its batches from, for every source."""

    def __init__(self, cfg: DictConfig, run_dir: Path, network: SketchQNetwork) -> None:
        self.cfg, self.network = cfg, network
        pretrain = cfg.pretrain
        self.source = PretrainSource(pretrain.source)
        self.blocks = -(-int(pretrain.epochs) // int(pretrain.refresh_every))
        self.style = stroke_style(cfg)
        self.bank = self.expert = self.dataset = None
        self.iteration_starts: list[int] = []
        if self.source is not PretrainSource.random_strokes:
            self.bank, _, drawings = training_references(cfg)
            self.bank = self.bank.to(cfg.device)
            self.expert = make_expert(cfg, self.bank, drawings)
        if self.source is PretrainSource.dagger:
            self.dataset = AggregatedDataset(run_dir / "dagger", int(pretrain.dagger.dataset_cap))
            self.iteration_starts = [round(i * self.blocks / int(pretrain.dagger.iterations))
                                     for i in range(int(pretrain.dagger.iterations))]

    def iteration_of(self, block: int) -> int:
        """DAgger iteration whose epochs include block ``block``."""
        return max(i for i, start in enumerate(self.iteration_starts) if start <= block)

    def is_iteration_end(self, epoch: int) -> bool:
        """Whether ``epoch`` epochs complete a DAgger iteration."""
        if self.source is not PretrainSource.dagger:
            return False
        block = epoch // int(self.cfg.pretrain.refresh_every)
        return epoch % int(self.cfg.pretrain.refresh_every) == 0 and block in (*self.iteration_starts[1:], self.blocks)

    def pool(self, block: int, logger: Logger | None, epoch: int) -> tuple[TensorDict, torch.Tensor]:
        """Block ``block``'s samples and the batch indices of the epochs it serves."""
        pretrain, cfg = self.cfg.pretrain, self.cfg
        generator = _generator(int(cfg.seed), _POOL_STREAM, block)
        count = int(pretrain.references_per_refresh)
        if self.source is PretrainSource.random_strokes:
            samples = random_stroke_samples(count, generator, int(pretrain.max_strokes), self.style, device=cfg.device)
        elif self.source is PretrainSource.expert:
            chosen = torch.randint(len(self.bank), (count,), generator=generator)
            samples = expert_samples(self.bank, self.expert, int(pretrain.total_strokes), chosen)
        else:
            samples = self._aggregated(block, logger, epoch)
        batches = torch.randint(len(samples), (int(pretrain.refresh_every), int(pretrain.batch_size)), generator=generator)
        return samples, batches

    def _aggregated(self, block: int, logger: Logger | None, epoch: int) -> TensorDict:
        """DAgger: the aggregated set of the iterations up to block ``block``'s, rolling out the new one."""
        iteration = self.iteration_of(block)
        if self.dataset.iterations < iteration + 1:
            if self.dataset.path(iteration).is_file():  # resumed: the rollouts are on disk already
                self.dataset.restore(iteration + 1)
            else:
                self.dataset.restore(iteration)
                self._rollouts(iteration, logger, epoch)
        return self.dataset.samples

    def _rollouts(self, iteration: int, logger: Logger | None, epoch: int) -> None:
        dagger, cfg = self.cfg.pretrain.dagger, self.cfg
        generator = _generator(int(cfg.seed), _ROLLOUT_STREAM, iteration)
        indices = torch.randperm(len(self.bank), generator=generator)[: int(dagger.rollouts_per_iteration)]
        probability = beta(iteration, float(dagger.beta_start), float(dagger.beta_decay))
        self.network.eval()
        samples, figures = dagger_rollout(self.network, self.expert, self.bank, indices, int(cfg.env.total_strokes),
                                          probability, generator, avoid_revisits=bool(cfg.model.avoid_revisits))
        self.network.train()
        self.dataset.add(samples, iteration)
        log_metrics(logger, {**figures, "dagger/beta": probability, "dagger/iteration": iteration,
                             "dagger/dataset_size": len(self.dataset)}, epoch)

    def batch(self, samples: TensorDict, index: torch.Tensor) -> TensorDict:
        """The samples at ``index``, with the packed references looked up where a pool keeps ``reference_id`` only."""
        batch = samples[index.to(samples.device)]
        if "reference" not in batch.keys():
            batch["reference"] = self.bank["reference"][batch["reference_id"].squeeze(-1)]
        return batch


def init_checkpoint(cfg: DictConfig) -> Path | None:
    """``pretrain.init`` (relative to the repository) as an existing file, or ``None``: fine-tuning
    starts from that checkpoint's network."""
    if cfg.pretrain.init is None:
        return None
    path = repo_path(cfg.pretrain.init)
    if not path.is_file():
        raise FileNotFoundError(f"pretrain.init={cfg.pretrain.init}: no checkpoint at {path}")
    return path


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
    torch.manual_seed(int(cfg.seed))
    device = torch.device(cfg.device)

    network = starting_network(cfg, init_checkpoint(cfg), device)
    # The fused kernel updates all parameter tensors in one pass: ~6x faster than the default on CPU.
    optimizer = torch.optim.Adam(network.parameters(), lr=float(pretrain.lr), fused=True)
    start_epoch, metrics, history = 0, {}, []
    if cfg.resume and last_path.is_file():
        payload = load_checkpoint(last_path, device)
        network.qnet.load_state_dict(payload["qnet"])
        optimizer.load_state_dict(payload["optimizer"])
        start_epoch, metrics, history = int(payload["epoch"]), dict(payload["metrics"]), list(payload["history"])

    # Held-out random-stroke references: the pre-training distribution itself, as action accuracy and as
    # greedy redraws, beside the real sketches below (what separates a distribution shift from a defect).
    heldout_references = draw_random_references(int(pretrain.eval.heldout_references),
                                                _generator(int(cfg.seed), _HELDOUT_STREAM), int(pretrain.max_strokes),
                                                stroke_style(cfg), device=device)
    heldout = supervised_samples(heldout_references)
    heldout_references = heldout_references.select("reference", "start", "category")
    references = evaluation_references(cfg, int(pretrain.eval.sketches_per_category),
                                       int(pretrain.eval.placements)).to(device)
    pools = SamplePools(cfg, run_dir, network)
    logger = make_logger(cfg, run_dir, "pretrain")

    avoid_revisits = bool(cfg.model.avoid_revisits)

    def checkpoint(path: Path, epoch: int) -> None:
        actor = make_qvalue_actor(network.qnet, device=device, avoid_revisits=avoid_revisits)
        save_checkpoint(path, {**agent_state(actor), "qnet": network.qnet.state_dict(), "optimizer": optimizer.state_dict(),
                               "epoch": epoch, "config": to_container(cfg), "metrics": metrics, "history": history})

    def evaluate(epoch: int) -> None:
        network.eval()
        row = {f"eval/heldout_{key}": value for key, value in action_accuracy(network, heldout).items()}
        actor = make_qvalue_actor(network.qnet, device=device, bf16=network.bf16, avoid_revisits=avoid_revisits)
        row["eval/heldout_similarity"] = greedy_similarity(cfg, actor, heldout_references,
                                                           int(pretrain.total_strokes))["eval/similarity"]
        row.update(greedy_similarity(cfg, actor, references, int(pretrain.total_strokes)))
        network.train()
        metrics.update(row)
        history.append({"epoch": epoch, **row})
        log_metrics(logger, row, epoch)
        progress.write(f"epoch {epoch}: " + ", ".join(f"{key} {value:.4f}" for key, value in row.items()))

    epochs, refresh_every = int(pretrain.epochs), int(pretrain.refresh_every)
    samples, batches, pool_index = None, None, -1
    running_loss, running_correct, running_count, tic = 0.0, 0, 0, time.perf_counter()
    progress = tqdm(range(start_epoch, epochs), initial=start_epoch, total=epochs, desc="pretrain", disable=not pretrain.progress)
    for epoch in progress:
        for group in optimizer.param_groups:
            group["lr"] = learning_rate(cfg, epoch)
        if epoch // refresh_every != pool_index:
            pool_index = epoch // refresh_every
            samples, batches = pools.pool(pool_index, logger, epoch)
        batch = pools.batch(samples, batches[epoch % refresh_every])
        if pretrain.max_shift:  # each epoch's shifts from its own generator: a resumed run moves the same way
            batch = translated_at_random(batch, int(pretrain.max_shift), _generator(int(cfg.seed), _SHIFT_STREAM, epoch),
                                         int(network.qnet.options["canvas_size"]))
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
            log_metrics(logger, row, done)
            progress.set_postfix(loss=f"{row['train/loss']:.3f}", acc=f"{row['train/accuracy']:.3f}")
            running_loss, running_correct, running_count, tic = 0.0, 0, 0, time.perf_counter()
        iteration_end = pools.is_iteration_end(done)
        if done % int(pretrain.eval.interval) == 0 or done == epochs or iteration_end:
            evaluate(done)
        if (done % int(pretrain.checkpoint_interval) == 0 or iteration_end) and done < epochs:
            checkpoint(last_path, done)
    metrics["epochs"] = epochs
    checkpoint(final_path, epochs)
    return final_path


def refinement_config(cfg: DictConfig, run: int, init: Path) -> DictConfig:
    """The config of DAgger refinement run ``run`` (1, 2, ...): ``pretrain.dagger.refine``'s iterations,
    epochs and learning rates, from ``init``'s network, the learner alone (beta 0), seed + ``run - 1``."""
    refine = cfg.pretrain.dagger.refine
    sub = copy.deepcopy(cfg)
    sub.seed = int(cfg.seed) + run - 1
    sub.pretrain.init = str(init)
    sub.pretrain.epochs, sub.pretrain.lr, sub.pretrain.lr_end = int(refine.epochs), float(refine.lr), float(refine.lr_end)
    sub.pretrain.dagger.iterations, sub.pretrain.dagger.beta_start = int(refine.iterations), 0.0
    sub.pretrain.dagger.refine.runs = 0
    return sub


def run_pretraining_and_refinements(cfg: DictConfig, run_dir: Path) -> Path:
    """Pre-train, then run ``pretrain.dagger.refine.runs`` DAgger refinements in ``refine_<k>/``, each
    from the network before; returns the last network's checkpoint.

    A refinement samples only the states the finished network visits itself and fits them at a lower
    learning rate: what the first run's mixed, high-rate iterations leave undone (docs/results.md, the
    shipped recipe from scratch).
    """
    path = run_pretraining(cfg, run_dir)
    for run in range(1, int(cfg.pretrain.dagger.refine.runs) + 1):
        path = run_pretraining(refinement_config(cfg, run, path), Path(run_dir) / f"refine_{run}")
    return path
