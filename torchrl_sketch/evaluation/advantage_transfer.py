"""Whether a move's advantage belongs to the sketch or to the exact pixels: the same state moved one pixel.

``python -m torchrl_sketch.evaluation.advantage_transfer AGENT [--candidates K] [--moves 0,10,30,60]``

At move ``t`` of the agent's greedy episode on each validation sketch, its top ``K`` actions by Q are
each played and followed by the greedy agent to the episode's end (the exact returns that
:class:`~torchrl_sketch.training.lookahead.RolloutLookahead` ranks). The same ``K`` actions (moves are
relative to the pen) are then played in a copy of the state moved one pixel right, and one pixel
down: the same sketch, the same drawing so far, the same pen. Per move it reports

- the return that the best of the ``K`` gains over the agent's own choice (what planning collects);
- per copy, the correlation of the ``K`` actions' advantages (return minus the mean of the ``K``) in
  the episode and in the copy, and what the action best in the copy gains in the episode (beside the
  best action's gain over the same sketches). A sketch whose pen or ink the move would take off the
  canvas has no copy; the copies made are counted.

A gain that a network could learn from the sketch holds in a copy one pixel away: the copy's best
action also gains in the episode. A gain that exists only at the exact pixels (the greedy
continuation's chaos) does not, and no training on other sketches can teach it.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import torch
from tensordict import TensorDict

from torchrl_sketch import canvas
from torchrl_sketch.data import PLACEMENTS, translate_references
from torchrl_sketch.envs import SketchEnv
from torchrl_sketch.training.common import run_agent
from torchrl_sketch.training.lookahead import RolloutLookahead, masked_q_values

OFFSETS = {name: PLACEMENTS[name] for name in ("right", "down")}


def advantage_transfer(agent_path, candidates: int = 8, moves: Sequence[int] = (0, 10, 30, 60),
                       per_category: int | None = None) -> dict:
    """Per move in ``moves``: the best of ``candidates``' gain, and per one-pixel copy the correlation of
    the advantages and the episode's gain from the copy's best action (both means over the sketches)."""
    cfg, actor, references = run_agent(agent_path, per_category)
    strokes, size = int(cfg.dqn.total_strokes), int(cfg.data.canvas_size)

    def started(bank):  # as the lookahead probe's: the similarity gain rewards every move
        def make(num_envs: int) -> SketchEnv:
            return SketchEnv(bank, batch_size=num_envs, pixel_strokes=strokes, total_strokes=strokes)
        env = make(len(bank))
        env.reset(TensorDict({"reference_index": torch.arange(len(bank))}, batch_size=[len(bank)]))
        return env, make

    def returns(env, make, actions):
        rewards, _ = RolloutLookahead(actor, env, make, candidates).rollouts(actions)
        return rewards.sum(2)

    result = {"sketches": len(references), "candidates": candidates, "moves": {}}
    with torch.no_grad():
        for move in moves:
            episodes, make = started(references)
            for _ in range(move):
                episodes.advance(actor(episodes.observe())["action"])
            actions = masked_q_values(actor, episodes.observe()).topk(candidates, dim=1).indices
            own = returns(episodes, make, actions)  # column 0: the agent's own choice
            row = {"best_gain": float((own.max(1).values - own[:, 0]).mean())}
            for name, (dx, dy) in OFFSETS.items():  # the sketches whose pen and ink stay on the canvas
                kept = (episodes.movable(dx, dy) & canvas.keeps_ink(references["reference"], dx, dy, size)).nonzero()[:, 0]
                moved, moved_make = started(translate_references(references[kept], dx, dy, size))
                moved.copy_moved(episodes, dx, dy, kept)
                copy, here = returns(moved, moved_make, actions[kept]), own[kept]
                advantages = torch.stack([(here - here.mean(1, keepdim=True)).flatten(),
                                          (copy - copy.mean(1, keepdim=True)).flatten()])
                best_there = here[torch.arange(len(kept)), copy.argmax(1)]
                row[name] = {"sketches": len(kept), "correlation": float(torch.corrcoef(advantages)[0, 1]),
                             "gain_of_its_best": float((best_there - here[:, 0]).mean()),
                             "best_gain": float((here.max(1).values - here[:, 0]).mean())}
            result["moves"][move] = row
    return result


def main(argv: Sequence[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m torchrl_sketch.evaluation.advantage_transfer",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("agent", help="an agent checkpoint that holds its run's config (checkpoints/agent_dqn.pt)")
    parser.add_argument("--candidates", type=int, default=8, help="top actions by Q tried at each move (default 8)")
    parser.add_argument("--moves", default="0,10,30,60", help="the greedy episode's moves to test, comma-separated")
    parser.add_argument("--per-category", type=int, help="validation sketches per category (default: the run's own)")
    parser.add_argument("--threads", type=int, help="torch threads (default: torch's)")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    moves = [int(move) for move in args.moves.split(",")]
    result = advantage_transfer(args.agent, args.candidates, moves, args.per_category)
    print(f"{result['sketches']} validation sketches, the agent's top {args.candidates} actions at each move\n"
          "| move | best action's gain | " + " | ".join(f"moved {name}: correlation | moved {name}: its best's gain"
                                                      for name in OFFSETS) + " |\n" + "|---" * (2 + 2 * len(OFFSETS)) + "|")
    for move, row in result["moves"].items():
        cells = [f"{row[name]['correlation']:.2f} | {row[name]['gain_of_its_best']:+.2f}" for name in OFFSETS]
        print(f"| {move} | {row['best_gain']:+.2f} | " + " | ".join(cells) + " |")
    counts = [f"move {move}: " + " / ".join(str(row[name]["sketches"]) for name in OFFSETS)
              for move, row in result["moves"].items()]
    print(f"sketches with a copy ({' / '.join(OFFSETS)}): " + ", ".join(counts))
    return result


if __name__ == "__main__":
    main()
