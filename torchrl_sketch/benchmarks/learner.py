"""Learner throughput: ``python -m torchrl_sketch.bench learner [--json FILE] [--batch-size 128]``.

Gradient updates per second of the paper's Q-network for the two learning steps of the project,
each measured twice in the same process on the same network and the same batch:

* ``pipeline``: what training runs. Supervised: :class:`~torchrl_sketch.models.SketchQNetwork` on
  the compact observation + cross-entropy. Double-DQN: TorchRL's ``DQNLoss(double_dqn=True)`` on a
  replay-sample TensorDict (compact observation keys + ``"next"``) with a TD(0) estimator.
* ``bare``: a hand-written PyTorch loop doing the same arithmetic on plain tensors (streams expanded
  with the same functions, double-DQN target written out, the next state's streams built once).

``pipeline_per_s / bare_per_s`` is the price of the TorchRL/TensorDict plumbing.
Each in fp32 and under ``torch.autocast("cpu", dtype=torch.bfloat16)`` (or CUDA autocast on a GPU).
"""

from __future__ import annotations

import argparse
import copy
import time

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torchrl.objectives import DQNLoss

from torchrl_sketch import canvas
from torchrl_sketch.envs.observation import distance_map, local_patch
from torchrl_sketch.models.qnet import OBSERVATION_KEYS, QNetwork, SketchQNetwork, make_qvalue_actor
from torchrl_sketch.config import compose_config
from torchrl_sketch.training.pretrain import stroke_style
from torchrl_sketch.training.random_strokes import random_stroke_samples

GAMMA = 0.9


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m torchrl_sketch.bench learner", description=__doc__)
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--seconds", type=float, default=3.0, help="measuring time per figure (after warm-up)")
    p.add_argument("--warmup", type=int, default=3, help="updates before measuring")
    p.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    p.add_argument("--device", default="cpu")
    p.add_argument("--dtypes", nargs="+", default=["fp32", "bf16"], choices=["fp32", "bf16"])
    p.add_argument("--steps", nargs="+", default=["supervised", "double_dqn"], choices=["supervised", "double_dqn"])
    p.add_argument("--seed", type=int, default=0)
    return p


def _replay_sample(batch_size: int, generator: torch.Generator, device: torch.device) -> TensorDict:
    """A replay-buffer-shaped batch: observation keys, action, and ``next`` (observation, reward, done)."""
    cfg = compose_config("pretrain")
    samples = random_stroke_samples(max(4, batch_size // 25), generator, int(cfg.pretrain.max_strokes), stroke_style(cfg),
                                    device=device)
    index = torch.randint(len(samples) - 1, (batch_size,), generator=generator).to(device)
    current, following = samples[index], samples[index + 1]
    shape = (batch_size, 1)
    next_td = following.select(*OBSERVATION_KEYS)
    next_td["reward"] = torch.randn(shape, generator=generator).to(device)
    next_td["done"] = torch.rand(shape, generator=generator).to(device) < 0.05
    next_td["terminated"] = next_td["done"].clone()
    sample = current.select(*OBSERVATION_KEYS, "action")
    sample["next"] = next_td
    return sample


def _streams(obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """The global and local streams from plain tensors (the arithmetic of ``expand_observation``)."""
    generated = canvas.unpack_canvas(obs["canvas"]).float()
    reference = canvas.unpack_canvas(obs["reference"]).float()
    colour = obs["pen_down"].float().unsqueeze(-1).expand_as(generated)
    global_stream = torch.stack([generated, reference, distance_map(obs["pen"]), colour], dim=1)
    return global_stream, local_patch(generated, obs["pen"]).unsqueeze(1)


def _measure(update, seconds: float, warmup: int, device: torch.device) -> float:
    for _ in range(warmup):
        update()
    _synchronize(device)
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        update()
        count += 1
    _synchronize(device)
    return count / (time.perf_counter() - start)


def _synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _supervised_updates(sample: TensorDict, device: torch.device, bf16: bool):
    """(pipeline, bare) update closures of the supervised cross-entropy step."""
    torch.manual_seed(0)
    network = SketchQNetwork(QNetwork(), bf16=bf16).to(device)
    bare_net = copy.deepcopy(network.qnet)
    opt = torch.optim.Adam(network.parameters(), lr=1e-5, fused=True)
    bare_opt = torch.optim.Adam(bare_net.parameters(), lr=1e-5, fused=True)
    tensors = {key: sample[key] for key in (*OBSERVATION_KEYS, "action")}

    def pipeline() -> None:
        logits = network(*(sample[key] for key in OBSERVATION_KEYS))
        loss = F.cross_entropy(logits, sample["action"])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def bare() -> None:
        global_stream, local = _streams(tensors)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            logits = bare_net(global_stream, local)
        loss = F.cross_entropy(logits.float(), tensors["action"])
        bare_opt.zero_grad(set_to_none=True)
        loss.backward()
        bare_opt.step()

    return pipeline, bare


def _double_dqn_updates(sample: TensorDict, device: torch.device, bf16: bool):
    """(pipeline, bare) update closures of the Double-DQN step (online argmax, target value, L2)."""
    torch.manual_seed(0)
    actor = make_qvalue_actor(QNetwork(), device=device, bf16=bf16)
    loss_module = DQNLoss(actor, double_dqn=True, delay_value=True, loss_function="l2", action_space="categorical")
    loss_module.make_value_estimator(gamma=GAMMA)
    opt = torch.optim.Adam(loss_module.parameters(), lr=1e-6, fused=True)

    bare_net = copy.deepcopy(actor.module[0].module.qnet)
    target_net = copy.deepcopy(bare_net).requires_grad_(False)
    bare_opt = torch.optim.Adam(bare_net.parameters(), lr=1e-6, fused=True)
    obs = {key: sample[key] for key in OBSERVATION_KEYS}
    next_obs = {key: sample["next", key] for key in OBSERVATION_KEYS}
    action, reward = sample["action"], sample["next", "reward"].squeeze(-1)
    not_done = (~sample["next", "terminated"]).squeeze(-1).float()

    def pipeline() -> None:
        loss = loss_module(sample)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def bare() -> None:
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            q_taken = bare_net(*_streams(obs)).float().gather(1, action[:, None]).squeeze(1)
            with torch.no_grad():
                next_streams = _streams(next_obs)
                next_action = bare_net(*next_streams).float().argmax(1, keepdim=True)
                next_value = target_net(*next_streams).float().gather(1, next_action).squeeze(1)
        target = reward + GAMMA * not_done * next_value
        loss = F.mse_loss(q_taken, target)
        bare_opt.zero_grad(set_to_none=True)
        loss.backward()
        bare_opt.step()

    return pipeline, bare


def run(args: argparse.Namespace) -> dict:
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    sample = _replay_sample(args.batch_size, torch.Generator().manual_seed(args.seed), device)
    builders = {"supervised": _supervised_updates, "double_dqn": _double_dqn_updates}
    rows = []
    print(f"learner updates/s, batch {args.batch_size}, {args.threads} threads, {device}")
    for step in args.steps:
        for dtype in args.dtypes:
            pipeline, bare = builders[step](sample, device, dtype == "bf16")
            pipeline_per_s = _measure(pipeline, args.seconds, args.warmup, device)
            bare_per_s = _measure(bare, args.seconds, args.warmup, device)
            rows.append({"step": step, "dtype": dtype, "pipeline_per_s": pipeline_per_s, "bare_per_s": bare_per_s})
            print(
                f"  {step:<10} {dtype}: pipeline {pipeline_per_s:7.2f}/s  bare {bare_per_s:7.2f}/s  "
                f"ratio {pipeline_per_s / bare_per_s:.2f}"
            )
    return {"learner": rows}
