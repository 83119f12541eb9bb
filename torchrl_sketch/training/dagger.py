"""DAgger (Ross, Gordon and Bagnell, 2011): the learner's own states, labelled by the expert.

Supervised pre-training on expert demonstrations shows the network only the states the expert
visits; once the learner errs (a stroke ends one pixel short, the pen stays down after a stroke),
it meets states it has never seen. DAgger rolls out the current network, mixed with the expert
(each environment takes the expert's action with probability ``beta_i`` at every step,
``beta_i = beta_start * beta_decay ** i`` in iteration ``i``), labels every visited state with the
expert's action, adds those samples to the aggregated data set (the oldest dropped beyond
``dataset_cap``) and keeps training with the same cross-entropy loss.

Each iteration's samples are written to ``<run dir>/dagger/iteration_<i>.pt`` once they exist, so
a resumed run rebuilds the aggregated set exactly and continues from its last checkpoint.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase

from torchrl_sketch.envs import SketchEnv
from torchrl_sketch.models.qnet import OBSERVATION_KEYS, SketchQNetwork, qvalue_actor_of
from torchrl_sketch.runs import load_checkpoint, save_checkpoint
from torchrl_sketch.training.expert import EXPERT_IN_KEYS, SketchExpert

DAGGER_KEYS = ("canvas", "pen", "pen_down", "step_count", "reference_id", "action")
"""Keys of an aggregated sample: the observation without the packed reference (looked up from
``reference_id`` when a batch is drawn, 882 bytes a sample saved) and the expert's action."""


def beta(iteration: int, beta_start: float, beta_decay: float) -> float:
    """Probability of the expert's action in the rollouts of ``iteration``."""
    return beta_start * beta_decay**iteration


@torch.no_grad()
def dagger_rollout(
    network: SketchQNetwork,
    expert: SketchExpert,
    references: TensorDictBase,
    indices: torch.Tensor,
    total_strokes: int,
    expert_probability: float,
    generator: torch.Generator,
    *,
    avoid_revisits: bool,
) -> tuple[TensorDict, dict[str, float]]:
    """Episodes of the learner mixed with the expert on ``references[indices]``, every state expert-labelled.

    ``avoid_revisits``: the learner's argmax follows the environment's ``"action_mask"`` as the agent
    does (``model.avoid_revisits``), so the data hold the states that agent meets.

    Returns the samples (:data:`DAGGER_KEYS`, batch ``[len(indices) * total_strokes]``, ``"action"``
    the expert's) and figures of the rollout: the share of steps the learner chose, how often it
    agreed with the expert there, and the episodes' final similarity.
    """
    count = len(indices)
    env = SketchEnv(references, batch_size=count, device=references.device, pixel_strokes=total_strokes,
                    total_strokes=total_strokes)
    td = env.reset(TensorDict(reference_index=indices.to(env.device), batch_size=[count], device=env.device))
    actor = qvalue_actor_of(network, avoid_revisits)  # the agent's own argmax, mask and all
    steps, learner_steps, agreed = [], 0, 0
    for _ in range(total_strokes):
        label = expert(*(td[key] for key in EXPERT_IN_KEYS))
        learner = actor(td.select(*OBSERVATION_KEYS, "action_mask"))["action"]
        by_learner = torch.rand(count, generator=generator).to(env.device) >= expert_probability
        learner_steps += int(by_learner.sum())
        agreed += int((by_learner & (learner == label)).sum())
        steps.append(td.select(*DAGGER_KEYS[:-1]).set("action", label))
        td = env.step(td.set("action", torch.where(by_learner, learner, label)))["next"]
    samples = torch.stack(steps, dim=1).reshape(-1)
    figures = {
        "dagger/learner_share": learner_steps / (count * total_strokes),
        "dagger/learner_agreement": agreed / max(learner_steps, 1),
        "dagger/rollout_similarity": float(td["similarity"].mean()),
    }
    return samples, figures


class AggregatedDataset:
    """DAgger's growing data set: iteration files on disk, the newest ``cap`` samples in memory."""

    def __init__(self, folder: Path, cap: int) -> None:
        self.folder, self.cap = Path(folder), int(cap)
        self.samples: TensorDict | None = None
        self.iterations = 0
        """How many iterations' samples are aggregated."""

    def path(self, iteration: int) -> Path:
        return self.folder / f"iteration_{iteration}.pt"

    def add(self, samples: TensorDict, iteration: int) -> None:
        """Save iteration ``iteration``'s samples, then aggregate them."""
        if iteration != self.iterations:
            raise ValueError(f"iteration {iteration} added after {self.iterations} aggregated iterations")
        save_checkpoint(self.path(iteration), samples.to_dict())
        self._append(samples)

    def restore(self, iterations: int) -> None:
        """Aggregate the first ``iterations`` iterations from their files (what a resumed run had)."""
        if iterations == self.iterations:
            return
        self.samples, self.iterations = None, 0
        for iteration in range(iterations):
            stored = load_checkpoint(self.path(iteration))
            self._append(TensorDict(stored, batch_size=[len(stored["action"])]))

    def _append(self, samples: TensorDict) -> None:
        merged = samples if self.samples is None else torch.cat([self.samples, samples])
        self.samples = merged[-self.cap :] if len(merged) > self.cap else merged
        self.iterations += 1

    def __len__(self) -> int:
        return 0 if self.samples is None else len(self.samples)
