"""How much an agent's own returns could still improve it: its greedy episodes against one step of policy iteration.

``python -m torchrl_sketch.evaluation.lookahead AGENT [--candidates K] [--moves N] [--per-category N]``

The agent redraws the validation sketches of its run (its config, precision and revisit mask) once
greedily and once improved by its own rollouts (:class:`torchrl_sketch.training.lookahead.RolloutLookahead`:
each move the best of its ``K`` top actions by Q, each followed by the agent to the episode's end).
The gap between the two is what one exact step of policy iteration finds in the agent's returns;
``dqn.demonstrations.source=lookahead`` trains on such episodes. The improved redraw costs ``K - 1``
rollouts to the episode's end per move: about ``75 * (K - 1)`` greedy episodes' worth; ``--moves N``
improves only each episode's first N moves, where most of the gain lies. It also says
how much of the improvement the changed moves that gained at least ``--min-return-gain`` of return
hold (the moves ``dqn.demonstrations.min_return_gain`` would teach).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import torch

from torchrl_sketch.envs import SketchEnv
from torchrl_sketch.envs.rollout import Episodes, run_episodes
from torchrl_sketch.training.common import run_agent
from torchrl_sketch.training.lookahead import RolloutLookahead


def summary(episodes: Episodes) -> dict[str, float]:
    """Mean similarity, unfinished share and return of a redraw."""
    return {"similarity": float(episodes.similarity.mean()), "unfinished": float(episodes.unfinished.float().mean()),
            "return": float(episodes.total_reward.mean())}


def lookahead_gain(agent_path, candidates: int = 4, per_category: int | None = None,
                   min_return_gain: float = 1.0, moves: int | None = None) -> dict[str, dict]:
    """The greedy and the improved redraws of the run's validation sketches: each a :func:`summary`,
    the improved one with its share of changed moves, the share of those that gained at least
    ``min_return_gain`` and their share of all the return gained, and its seconds."""
    cfg, actor, references = run_agent(agent_path, per_category)
    strokes = int(cfg.dqn.total_strokes)

    def env(num_envs: int) -> SketchEnv:  # as the periodic evaluation's: the similarity gain rewards every move
        return SketchEnv(references, batch_size=num_envs, pixel_strokes=strokes, total_strokes=strokes)

    greedy = run_episodes(env(len(references)), actor)
    episodes = env(len(references))
    policy = RolloutLookahead(actor, episodes, env, candidates, moves)
    started = time.perf_counter()
    improved = run_episodes(episodes, policy)
    seconds = time.perf_counter() - started
    gains = policy.changed_gains
    decisive = gains >= min_return_gain
    return {"greedy": summary(greedy),
            "lookahead": {**summary(improved), "changed_moves": policy.changed_moves / (len(references) * strokes),
                          "decisive_moves": float(decisive.float().mean()) if len(gains) else 0.0,
                          "decisive_gain": float(gains[decisive].sum() / gains.sum()) if len(gains) else 0.0,
                          "seconds": seconds},
            "sketches": len(references)}


def main(argv: Sequence[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m torchrl_sketch.evaluation.lookahead",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("agent", help="an agent checkpoint that holds its run's config (a Double-DQN run's "
                                      "dqn_best.pt or dqn_last.pt, checkpoints/agent_dqn.pt)")
    parser.add_argument("--candidates", type=int, default=4, help="top actions by Q tried at every move (default 4)")
    parser.add_argument("--moves", type=int, help="improve only each episode's first N moves (default: every move)")
    parser.add_argument("--per-category", type=int, help="validation sketches per category (default: the run's own)")
    parser.add_argument("--min-return-gain", type=float, default=1.0,
                        help="report the changed moves that gained at least this much return (default 1)")
    parser.add_argument("--threads", type=int, help="torch threads (default: torch's)")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    result = lookahead_gain(args.agent, args.candidates, args.per_category, args.min_return_gain, args.moves)
    greedy, improved = result["greedy"], result["lookahead"]
    which = "per move" if args.moves is None else f"at each of the first {args.moves} moves"
    print(f"{result['sketches']} validation sketches, {args.candidates} candidates {which}\n"
          "| policy | similarity | unfinished | return |\n|---|---|---|---|")
    for name, row in (("greedy agent", greedy), ("agent improved by its rollouts", improved)):
        print(f"| {name} | {100 * row['similarity']:.2f} | {100 * row['unfinished']:.1f}% | {row['return']:.2f} |")
    print(f"moves changed: {100 * improved['changed_moves']:.1f}%, {improved['seconds']:.0f} s; "
          f"{100 * improved['decisive_moves']:.1f}% of them gained at least {args.min_return_gain:g} of return "
          f"and hold {100 * improved['decisive_gain']:.1f}% of all it gained")
    return result


if __name__ == "__main__":
    main()
