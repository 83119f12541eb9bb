"""How much of its demonstrations a training stage taught: agents' greedy moves against the labels.

``python -m torchrl_sketch.evaluation.label_fit DEMONSTRATIONS START AGENT [AGENT ...]``

``DEMONSTRATIONS`` is a Double-DQN run's ``checkpoints/demonstrations.pt``, ``START`` the network
the run started from. The states where the label (``"expert_action"``) differs from START's own
greedy move are the ones the stage has to teach: with ``dqn.demonstrations.source=lookahead`` the
moves the rollouts changed (with ``--min-return-gain``, only those that gained at least that much
return: :func:`~torchrl_sketch.training.lookahead.decisive_labels`). For each AGENT it prints the
share of those states where its greedy move is the label, and the share of the other states where
it still is. A stage that fails to lift the first share has not fitted its own training states,
before any question of how it generalises to new sketches.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import torch
from tensordict import TensorDict

from torchrl_sketch.models.qnet import OBSERVATION_KEYS, load_agent
from torchrl_sketch.runs import load_checkpoint
from torchrl_sketch.training.lookahead import decisive_labels

BATCH = 512


@torch.no_grad()
def greedy_moves(agent: str | Path, states: TensorDict, avoid_revisits: bool) -> torch.Tensor:
    """The greedy move ``[N]`` of ``agent`` in each of ``states`` ``[N]``, following the revisit mask
    if the demonstrations' run did."""
    actor = load_agent(agent, avoid_revisits=avoid_revisits)
    return torch.cat([actor(states[i:i + BATCH].clone())["action"] for i in range(0, len(states), BATCH)])


def label_fit(demonstrations: str | Path, start: str | Path, agents: Sequence[str | Path],
              min_return_gain: float = 0.0) -> dict:
    """The share of labels each agent makes, on the states where ``start`` does not and on the rest."""
    saved = load_checkpoint(demonstrations)
    episodes = TensorDict(saved["episodes"], batch_size=saved["batch_size"]).reshape(-1)
    labels = decisive_labels(episodes, min_return_gain, demonstrations)
    states = episodes.select(*OBSERVATION_KEYS, "action_mask")
    avoid_revisits = bool(saved["config"]["model"]["avoid_revisits"])
    to_teach = greedy_moves(start, states, avoid_revisits) != labels
    result = {"states": len(labels), "to_teach": int(to_teach.sum()), "agents": {}}
    for agent in agents:
        made = greedy_moves(agent, states, avoid_revisits) == labels
        result["agents"][str(agent)] = {"taught": float(made[to_teach].float().mean()) if to_teach.any() else 1.0,
                                        "kept": float(made[~to_teach].float().mean()) if (~to_teach).any() else 1.0}
    return result


def main(argv: Sequence[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m torchrl_sketch.evaluation.label_fit",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("demonstrations", help="a Double-DQN run's checkpoints/demonstrations.pt")
    parser.add_argument("start", help="the network that run started from (a pre-training or agent checkpoint)")
    parser.add_argument("agents", nargs="+", help="agent checkpoints to compare (dqn_best.pt, dqn_last.pt, ...)")
    parser.add_argument("--min-return-gain", type=float, default=0.0,
                        help="label only the lookahead's moves that gained at least this much return (default 0: all)")
    parser.add_argument("--threads", type=int, help="torch threads (default: torch's)")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    result = label_fit(args.demonstrations, args.start, args.agents, args.min_return_gain)
    print(f"{result['states']} states, {result['to_teach']} to teach "
          f"({100 * result['to_teach'] / result['states']:.1f}%: the label is not the start's move)\n"
          "| agent | labels made where the start's move differs | labels still made elsewhere |\n|---|---|---|")
    for agent, row in result["agents"].items():
        print(f"| {agent} | {100 * row['taught']:.1f}% | {100 * row['kept']:.1f}% |")
    return result


if __name__ == "__main__":
    main()
