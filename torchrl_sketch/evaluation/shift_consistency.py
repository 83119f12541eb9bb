"""Whether an agent draws the sketch or its exact pixels: its moves and drawings one pixel away.

``python -m torchrl_sketch.evaluation.shift_consistency AGENT [--per-category N] [--threads 1]``

The environment is exactly translation-equivariant: moving the canvas, the reference and the pen
one pixel gives the same sketch, whose correct moves (relative to the pen), rewards and similarity
are the same. A network need not be: the global stream's stride-4 convolutions see a one-pixel move
as another image. Over the agent's greedy episodes on the run's validation sketches this reports

- **move agreement**: the share of states where the agent makes the same move in the state and in
  its copies moved one pixel right, left, down and up (copies whose ink or pen would leave the canvas
  are not asked), over every move and over the moves before the drawing's last gain (moves to
  completion, :mod:`torchrl_sketch.envs.episode_metrics`);
- **drawings one pixel away**: the greedy episodes on the sketches moved one pixel each way, their
  mean similarity, how far each copy's final similarity lies from the unmoved drawing's (mean
  absolute difference), the mean over the five placements (what ``dqn.eval.placements=5`` scores
  during training) and the standard deviation over them, per sketch.

An agent that has learnt the sketch agrees with itself one pixel away; where it does not, its
outcome is partly a function of the pixel grid, which no training on other sketches can rank
(:mod:`torchrl_sketch.evaluation.advantage_transfer`). ``pretrain.max_shift`` and ``dqn.max_shift`` train on
moved copies.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_sketch.data import PLACEMENTS, placed_references
from torchrl_sketch.envs import SketchEnv
from torchrl_sketch.envs.observation import shift_range, translated
from torchrl_sketch.envs.rollout import run_episodes
from torchrl_sketch.training.common import run_agent
from torchrl_sketch.training.lookahead import masked_q_values

OFFSETS = dict(list(PLACEMENTS.items())[1:5])  # the copies one pixel right, left, down and up: placements 2-5


class AgreementCounter(TensorDictModuleBase):
    """The greedy ``actor``, which also asks every state's copies moved by ``OFFSETS`` for their move.

    :attr:`agree` and :attr:`asked` count, per move ``[T, B]``, the copies that made the agent's move and
    the copies asked (those whose ink and pen stay on the canvas)."""

    def __init__(self, actor, canvas_size: int) -> None:
        super().__init__()
        self.in_keys, self.out_keys = list(actor.in_keys), ["action"]
        self.actor, self.canvas_size = actor, canvas_size
        self.agree: list[torch.Tensor] = []
        self.asked: list[torch.Tensor] = []

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        own = masked_q_values(self.actor, tensordict).argmax(1)
        (low_x, high_x), (low_y, high_y) = shift_range(tensordict, 1, self.canvas_size)
        agree, asked = torch.zeros_like(own), torch.zeros_like(own)
        for dx, dy in OFFSETS.values():
            movable = (low_x <= dx) & (dx <= high_x) & (low_y <= dy) & (dy <= high_y)
            shift = torch.full_like(own, dx), torch.full_like(own, dy)
            theirs = masked_q_values(self.actor, translated(tensordict, *shift, self.canvas_size)).argmax(1)
            agree += (theirs == own) & movable
            asked += movable
        self.agree.append(agree)
        self.asked.append(asked)
        tensordict["action"] = own
        return tensordict


def shift_consistency(agent_path, per_category: int | None = None) -> dict:
    """Move agreement and the drawings one pixel away (the module's docstring) on the run's validation sketches."""
    cfg, actor, references = run_agent(agent_path, per_category)
    strokes, size = int(cfg.dqn.total_strokes), int(cfg.data.canvas_size)

    def env(bank) -> SketchEnv:  # as the periodic evaluation's: the similarity gain rewards every move
        return SketchEnv(bank, batch_size=len(bank), pixel_strokes=strokes, total_strokes=strokes)

    counter = AgreementCounter(actor, size)
    episodes = run_episodes(env(references), counter)
    agree, asked = torch.stack(counter.agree).cpu(), torch.stack(counter.asked).cpu()  # [T, B]
    moves = torch.arange(len(agree)).unsqueeze(1)
    gaining = moves < episodes.moves_to_completion.unsqueeze(0)  # [T, B]: the moves before the drawing is done
    copies = placed_references(references, 1 + len(OFFSETS), size)[len(references):]  # all but the unmoved
    moved = dict(zip(OFFSETS, run_episodes(env(copies), actor).similarity.view(len(OFFSETS), len(references))))
    placements = torch.stack([episodes.similarity, *moved.values()])  # [5, B]
    return {
        "sketches": len(references),
        "agreement": float(agree.sum() / asked.sum()),
        "agreement_gaining": float(agree[gaining].sum() / asked[gaining].sum()),  # nan: no move before a last gain
        "gaining_moves": int(gaining.sum()),
        "asked": float(asked.float().mean() / len(OFFSETS)),
        "similarity": float(episodes.similarity.mean()),
        "moved_similarity": {name: float(value.mean()) for name, value in moved.items()},
        "moved_difference": {name: float((value - episodes.similarity).abs().mean()) for name, value in moved.items()},
        "placement_mean": float(placements.mean()),  # what dqn.eval.placements=5 scores
        "placement_std": float(placements.std(0).mean()),
    }


def main(argv: Sequence[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m torchrl_sketch.evaluation.shift_consistency",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("agent", help="an agent checkpoint that holds its run's config (a Double-DQN run's "
                                      "dqn_best.pt or dqn_last.pt, checkpoints/agent_dqn.pt)")
    parser.add_argument("--per-category", type=int, help="validation sketches per category (default: the run's own)")
    parser.add_argument("--threads", type=int, help="torch threads (default: torch's)")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    result = shift_consistency(args.agent, args.per_category)
    print(f"{result['sketches']} validation sketches, copies moved one pixel right, left, down and up\n"
          f"move agreement: {100 * result['agreement']:.1f}% of the copies asked make the agent's move "
          f"({100 * result['agreement_gaining']:.1f}% before the drawing's last gain; "
          f"{100 * result['asked']:.1f}% of the copies could be asked)\n"
          "| placement | similarity | mean abs. difference from unmoved |\n|---|---|---|\n"
          f"| unmoved | {100 * result['similarity']:.2f} | |")
    for name, value in result["moved_similarity"].items():
        print(f"| one pixel {name} | {100 * value:.2f} | {100 * result['moved_difference'][name]:.2f} |")
    print(f"mean over the five placements: {100 * result['placement_mean']:.2f}; standard deviation of a sketch's "
          f"similarity over them: {100 * result['placement_std']:.2f} points")
    return result


if __name__ == "__main__":
    main()
