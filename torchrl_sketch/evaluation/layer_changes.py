"""Which layers' change moves a trained agent's similarity: each layer group's change from the start alone.

``python -m torchrl_sketch.evaluation.layer_changes AGENT START``

``AGENT`` is a Double-DQN checkpoint (``dqn_best.pt``, ``dqn_last.pt``), ``START`` the checkpoint its
stage started from (``checkpoints/pretrained_qnet.pt``). For every layer group of the Q-network the
start gets that group's change alone, and the greedy agent redraws the validation sketches the run
evaluated (its ``dqn.eval.sketches_per_category``, its precision, its revisit mask). The head's change
counts without its mean over actions: a shift that every Q-value of a state shares, as the Q-head's
calibration makes, moves no ranking. A group whose change alone costs similarity is where a stage
damaged what the start knew; ``--random N`` adds N random changes of the same size in every
parameter, to tell the direction of the updates from their size. docs/double-dqn.md reads the
Double-DQN variants this way.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import torch
from omegaconf import OmegaConf

from torchrl_sketch.models.qnet import load_agent
from torchrl_sketch.precision import use_bf16
from torchrl_sketch.runs import load_checkpoint
from torchrl_sketch.training.common import evaluation_references, greedy_similarity

# Prefixes of the Q-network's parameter names (models/qnet.py), in the order the data flows.
LAYER_GROUPS = {"global convolutions": "global_network.", "local convolution": "local_network.",
                "FC 512": "output_network.0.", "head": "output_network.2."}
HEAD = LAYER_GROUPS["head"]


def in_groups(name: str, prefixes: Sequence[str]) -> bool:
    """Whether the actor's parameter ``name`` belongs to one of the layer groups ``prefixes`` name."""
    return name.split("qnet.", 1)[-1].startswith(tuple(prefixes))


def ranking_change(name: str, change: torch.Tensor) -> torch.Tensor:
    """The part of a parameter's change that can re-rank actions: the head's less its mean over actions."""
    return change - change.mean(0, keepdim=True) if in_groups(name, [HEAD]) else change


def with_changes(start: dict[str, torch.Tensor], agent: dict[str, torch.Tensor], prefixes: Sequence[str]) -> dict:
    """``start`` plus the change to ``agent`` in the groups ``prefixes`` name."""
    return {name: value + ranking_change(name, agent[name] - value) if in_groups(name, prefixes) else value
            for name, value in start.items()}


def set_parameters(actor, values: dict[str, torch.Tensor]) -> None:
    """Load ``values`` (by parameter name) into ``actor`` in place: one actor redraws every variant."""
    with torch.no_grad():
        for name, parameter in actor.named_parameters():
            parameter.copy_(values[name])


def random_change(start: dict[str, torch.Tensor], agent: dict[str, torch.Tensor], generator: torch.Generator) -> dict:
    """``start`` plus, in every parameter, a Gaussian change as large as the agent's (the head's without
    its mean over actions): a change of the same size in no learnt direction."""
    changed = {}
    for name, value in start.items():
        size = ranking_change(name, agent[name] - value).norm()
        noise = ranking_change(name, torch.randn(value.shape, generator=generator).to(value))
        changed[name] = value + noise * (size / noise.norm())
    return changed


def layer_changes(agent_path, start_path, per_category: int | None = None, random_draws: int = 0) -> list[dict]:
    """One row per layer group (and the start, and every change): relative size of the change and the
    validation similarity and unfinished share with it alone; then ``random_draws`` rows of
    :func:`random_change` (seeds 0, 1, ...)."""
    checkpoint = load_checkpoint(agent_path)
    cfg = OmegaConf.create(checkpoint["config"])
    bf16 = use_bf16(cfg)
    agent = {name: p.detach().clone() for name, p in load_agent(agent_path, bf16=bf16).named_parameters()}
    actor = load_agent(start_path, bf16=bf16, avoid_revisits=bool(checkpoint.get("avoid_revisits", False)))
    start = {name: p.detach().clone() for name, p in actor.named_parameters()}
    if start.keys() != agent.keys() or any(start[k].shape != agent[k].shape for k in start):
        raise ValueError(f"{agent_path} and {start_path} hold different networks: expected the checkpoint the "
                         "agent's stage started from")
    per_category = int(cfg.dqn.eval.sketches_per_category) if per_category is None else per_category
    references = evaluation_references(cfg, per_category)
    rows = []
    for group, prefixes in [("none (the start)", []), *((g, [p]) for g, p in LAYER_GROUPS.items()),
                            ("all (the agent)", list(LAYER_GROUPS.values()))]:
        names = [n for n in start if in_groups(n, prefixes)]
        change = sum(float(ranking_change(n, agent[n] - start[n]).square().sum()) for n in names) ** 0.5
        size = sum(float(start[n].square().sum()) for n in names) ** 0.5
        set_parameters(actor, with_changes(start, agent, prefixes))
        metrics = greedy_similarity(cfg, actor, references, int(cfg.dqn.total_strokes))
        rows.append({"layers": group, "relative_change": change / size if size else 0.0,
                     "similarity": metrics["eval/similarity"], "unfinished": metrics["eval/unfinished"]})
    whole = rows[-1]["relative_change"]
    for draw in range(random_draws):
        set_parameters(actor, random_change(start, agent, torch.Generator().manual_seed(draw)))
        metrics = greedy_similarity(cfg, actor, references, int(cfg.dqn.total_strokes))
        rows.append({"layers": f"random, seed {draw}", "relative_change": whole,
                     "similarity": metrics["eval/similarity"], "unfinished": metrics["eval/unfinished"]})
    return rows


def main(argv: Sequence[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(prog="python -m torchrl_sketch.evaluation.layer_changes",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("agent", help="the trained agent's checkpoint (a Double-DQN run's dqn_best.pt or dqn_last.pt)")
    parser.add_argument("start", help="the checkpoint its stage started from")
    parser.add_argument("--per-category", type=int, help="validation sketches per category (default: the run's own)")
    parser.add_argument("--random", type=int, default=0, metavar="N",
                        help="also N draws of a random change as large as the agent's in every parameter")
    parser.add_argument("--threads", type=int, help="torch threads (default: torch's)")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    rows = layer_changes(args.agent, args.start, args.per_category, args.random)
    print("| layers changed | relative change | validation similarity | unfinished |\n|---|---|---|---|")
    for row in rows:
        print(f"| {row['layers']} | {row['relative_change']:.4f} | {100 * row['similarity']:.1f} | "
              f"{100 * row['unfinished']:.1f}% |")
    return rows


if __name__ == "__main__":
    main()
