"""Learner throughput: ``python -m torchrl_sketch.bench learner [--json FILE] [--threads 1] [--repeats 5]``.

Gradient updates per second at batch 128, for every learning step of the project, each measured as
a *pipeline* (what training runs) beside a *bare* hand-written PyTorch loop doing the same
arithmetic on plain tensors (streams expanded by hand, targets written out):

* ``supervised``: the paper's network on compact observations + cross-entropy (pre-training);
* ``double_dqn``: the paper's network + TorchRL's ``DQNLoss(double_dqn=True)`` (``+experiment=paper``);
* ``recipe``: the ``+experiment=shipped`` update: its network (reference patch, remaining ink, time
  features), :class:`~torchrl_sketch.training.dqfd.DQfDLoss` on its ``dqn.n_steps`` returns with the margin term,
  the batch drawn from the agent's and the demonstrations' buffers.

``pipeline / bare`` is the price of the TorchRL/TensorDict plumbing. The machine is shared and its
speed drifts, so every update closure runs once per round, round after round (``--repeats``), and
each figure is the median over rounds with its spread; ratios are taken round by round.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torchrl.objectives import DQNLoss

from torchrl_sketch.config import compose_config
from torchrl_sketch.envs.observation import expand_observation, time_features
from torchrl_sketch.models.qnet import OBSERVATION_KEYS, QNetwork, SketchQNetwork, make_qnetwork, make_qvalue_actor
from torchrl_sketch.precision import resolve_precision, use_bf16
from torchrl_sketch.training.dqfd import DQfDLoss, large_margin_loss
from torchrl_sketch.training.pretrain import stroke_style
from torchrl_sketch.training.random_strokes import random_stroke_samples


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m torchrl_sketch.bench learner", description=__doc__)
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--seconds", type=float, default=2.0, help="measuring time per closure and round")
    p.add_argument("--repeats", type=int, default=5, help="rounds over all closures (medians are over rounds)")
    p.add_argument("--warmup", type=int, default=3, help="untimed updates before the first round")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    p.add_argument("--device", default="cpu")
    p.add_argument("--steps", nargs="+", default=["supervised", "double_dqn", "recipe"],
                   choices=["supervised", "double_dqn", "recipe"])
    p.add_argument("--seed", type=int, default=0)
    return p


def _replay_sample(batch_size: int, generator: torch.Generator, device: torch.device) -> TensorDict:
    """A replay-buffer-shaped batch of real random-stroke states: observation, action, expert action, next."""
    cfg = compose_config("pretrain")
    samples = random_stroke_samples(max(4, batch_size // 25), generator, int(cfg.pretrain.max_strokes), stroke_style(cfg),
                                    device=device)
    index = torch.randint(len(samples) - 1, (batch_size,), generator=generator).to(device)
    current, following = samples[index], samples[index + 1]
    shape = (batch_size, 1)
    next_td = following.select(*OBSERVATION_KEYS)
    next_td["reward"] = torch.randn(shape, generator=generator).to(device)
    next_td["terminated"] = torch.rand(shape, generator=generator).to(device) < 0.05
    next_td["done"] = next_td["terminated"].clone()
    sample = current.select(*OBSERVATION_KEYS, "action")
    sample["expert_action"] = torch.randint(242, (batch_size,), generator=generator).to(device)
    sample["next"] = next_td
    return sample


def _bare_inputs(qnet: QNetwork, td: TensorDict, bf16: bool) -> tuple[torch.Tensor, ...]:
    """The network's inputs from plain tensors (the arithmetic of ``QNetwork.expand``)."""
    options = qnet.options
    plain = {key: td[key] for key in OBSERVATION_KEYS}
    global_stream, local = expand_observation(plain, options["canvas_size"], options["patch_size"],
                                              options["local_reference"], options["remaining_ink"], options["coordinates"],
                                              torch.bfloat16 if bf16 else torch.float32)
    time = time_features(plain["step_count"], options["total_strokes"], options["pixel_strokes"]) if options["time_features"] else None
    return global_stream, local, time


def _optimiser(parameters, lr: float) -> torch.optim.Adam:
    return torch.optim.Adam(parameters, lr=lr, fused=True)


def _supervised(sample: TensorDict, qnet_factory, bf16: bool):
    torch.manual_seed(0)
    network, bare_net = SketchQNetwork(qnet_factory(), bf16=bf16), qnet_factory()
    bare_net.load_state_dict(network.qnet.state_dict())
    opt, bare_opt = _optimiser(network.parameters(), 1e-5), _optimiser(bare_net.parameters(), 1e-5)

    def pipeline() -> None:
        loss = F.cross_entropy(network(*(sample[key] for key in OBSERVATION_KEYS)), sample["action"])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def bare() -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            logits = bare_net(*_bare_inputs(bare_net, sample, bf16))
        loss = F.cross_entropy(logits.float(), sample["action"])
        bare_opt.zero_grad(set_to_none=True)
        loss.backward()
        bare_opt.step()

    return pipeline, bare


def _double_dqn(sample: TensorDict, qnet_factory, bf16: bool, gamma: float, n_steps: int = 1, margin: float = 0.0,
                margin_weight: float = 0.0, compile: bool = False):
    """(pipeline, bare): TorchRL's DQNLoss, or DQfDLoss when n-step returns or the margin term are on."""
    torch.manual_seed(0)
    actor = make_qvalue_actor(qnet_factory(), bf16=bf16, compile=compile)
    if n_steps == 1 and margin_weight == 0:
        loss_module = DQNLoss(actor, double_dqn=True, delay_value=True, loss_function="l2", action_space="categorical")
        loss_module.make_value_estimator(gamma=gamma)
    else:
        loss_module = DQfDLoss(actor, gamma=gamma, n_steps=n_steps, margin=margin, loss_function="l2",
                               action_space="categorical", td_weight=1.0)
        if margin_weight:
            sample = sample.clone(False).set("margin_weight", torch.full(sample.shape, float(margin_weight)))
    opt = _optimiser(loss_module.parameters(), 1e-6)
    bare_net, target_net = qnet_factory(), qnet_factory().requires_grad_(False)
    bare_net.load_state_dict(actor.module[0].module.qnet.state_dict())
    target_net.load_state_dict(bare_net.state_dict())
    bare_opt = _optimiser(bare_net.parameters(), 1e-6)
    action, reward = sample["action"], sample["next", "reward"].squeeze(-1)
    alive = (~sample["next", "terminated"]).squeeze(-1).float()
    discount = gamma**n_steps

    def pipeline() -> None:
        loss = loss_module(sample)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def bare() -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            q_values = bare_net(*_bare_inputs(bare_net, sample, bf16)).float()
            with torch.no_grad():
                next_inputs = _bare_inputs(bare_net, sample["next"], bf16)
                next_action = bare_net(*next_inputs).float().argmax(1, keepdim=True)
                next_value = target_net(*next_inputs).float().gather(1, next_action).squeeze(1)
        loss = F.mse_loss(q_values.gather(1, action[:, None]).squeeze(1), reward + discount * alive * next_value)
        if margin_weight:
            loss = loss + margin_weight * large_margin_loss(q_values, sample["expert_action"], margin)
        bare_opt.zero_grad(set_to_none=True)
        loss.backward()
        bare_opt.step()

    return pipeline, bare


def _closures(step: str, sample: TensorDict) -> dict[str, object]:
    """Named update closures of one step: ``{"<row> pipeline": fn, "<row> bare": fn, ...}``."""
    paper = compose_config("train", ["+experiment=paper"])
    gamma = float(paper.dqn.gamma)
    closures = {}
    if step == "supervised":
        for dtype in ("fp32", "bf16"):
            closures.update(_named(f"supervised {dtype}", _supervised(sample, QNetwork, dtype == "bf16")))
    elif step == "double_dqn":
        for dtype in ("fp32", "bf16"):
            closures.update(_named(f"double_dqn {dtype}", _double_dqn(sample, QNetwork, dtype == "bf16", gamma)))
    else:
        shipped = compose_config("train", ["+experiment=shipped"])
        dqn, bf16 = shipped.dqn, use_bf16(shipped)
        factory = lambda: make_qnetwork(shipped.model, shipped.env)
        closures.update(_named(f"recipe {'bf16' if bf16 else 'fp32'}", _double_dqn(
            sample, factory, bf16, float(dqn.gamma), int(dqn.n_steps), float(dqn.margin.margin),
            float(dqn.margin.weight), bool(shipped.model.compile))))
    return closures


def _named(row: str, pair) -> dict[str, object]:
    return {f"{row} pipeline": pair[0], f"{row} bare": pair[1]}


def _rate(update, seconds: float) -> float:
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        update()
        count += 1
    return count / (time.perf_counter() - start)


def _spread(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def run(args: argparse.Namespace) -> dict:
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    sample = _replay_sample(args.batch_size, torch.Generator().manual_seed(args.seed), device)
    closures = {}
    for step in args.steps:
        closures.update(_closures(step, sample))
    for update in closures.values():
        for _ in range(args.warmup):
            update()
    rounds = {name: [] for name in closures}
    for _ in range(args.repeats):
        for name, update in closures.items():
            rounds[name].append(_rate(update, args.seconds))

    auto = resolve_precision("auto", device)
    print(f"learner updates/s, batch {args.batch_size}, {args.threads} threads, {device}, "
          f"median [min-max] of {args.repeats} interleaved rounds")
    print(f"  precision=auto chooses {auto['chosen']} here: {auto['reason']}")
    rows = []
    for name in closures:
        if not name.endswith(" pipeline"):
            continue
        row = name.removesuffix(" pipeline")
        pipeline, bare = rounds[name], rounds[f"{row} bare"]
        ratio = [p / b for p, b in zip(pipeline, bare)]
        rows.append({"step": row, "pipeline_per_s": _spread(pipeline), "bare_per_s": _spread(bare),
                     "pipeline_over_bare": _spread(ratio)})
        mark = "  <- precision=auto" if row.endswith(auto["chosen"]) else ""
        print(f"  {row:<24} pipeline {_fmt(pipeline)}  bare {_fmt(bare)}  pipeline/bare {_fmt(ratio, '.2f')}{mark}")
    figures = {"learner": rows, "precision_auto": auto, "threads": args.threads, "batch_size": args.batch_size, "repeats": args.repeats}
    paper = rounds.get("double_dqn bf16 pipeline")
    recipe = next((rounds[name] for name in rounds if name.startswith("recipe") and name.endswith("pipeline")), None)
    if paper and recipe:
        speedup = [r / p for r, p in zip(recipe, paper)]
        figures["recipe_over_double_dqn_bf16"] = _spread(speedup)
        print(f"  recipe update / paper Double-DQN update (bf16): {_fmt(speedup, '.2f')}")
    return figures


def _fmt(values: list[float], spec: str = "7.2f") -> str:
    spread = _spread(values)
    return f"{spread['median']:{spec}} [{spread['min']:.2f}-{spread['max']:.2f}]"
