"""Environment throughput: ``python -m torchrl_sketch.bench env [--json FILE]``.

Times the full ``env.step_and_maybe_reset`` loop (observations, rewards, automatic resets) with
uniformly random actions on real Quick, Draw! references, for several batch sizes on the CPU and,
when present, on CUDA; then checks that the step time stays flat in the canvas size ``M`` (a step
touches only the pixels of one move, plus one copy of the packed canvas). Then the Gymnasium views
in the same run: the native vector env (``gymnasium.make_vec``, NumPy observations, next-step
autoreset) and the single env (``gymnasium.make``, with Gymnasium's default wrappers), both with
random actions and resets included. ``steps_per_s`` is wall-clock; ``steps_per_cpu_s`` divides by
this process's CPU time, which stays meaningful on a machine shared with other jobs.
"""

from __future__ import annotations

import argparse
import resource
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch

from torchrl_sketch import GYM_ID
from torchrl_sketch.data import PAPER_CATEGORIES, PAPER_TRAIN_CATEGORIES, build_references, load_category
from torchrl_sketch.envs import SketchEnv


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m torchrl_sketch.bench env", description=__doc__)
    p.add_argument("--batch", type=int, nargs="+", default=[1, 64, 256, 1024, 4096], help="environments per SketchEnv")
    p.add_argument("--canvas-sizes", type=int, nargs="+", default=[42, 84, 168], help="M values of the flat-with-M check")
    p.add_argument("--canvas-batch", type=int, default=1024, help="environments in the flat-with-M check")
    p.add_argument("--vector-envs", type=int, nargs="*", default=[1024], help="num_envs of the Gymnasium vector env rows")
    p.add_argument("--no-gym-single", dest="gym_single", action="store_false", help="skip the single Gymnasium env row")
    p.add_argument("--devices", nargs="+", default=None, help="default: cpu, plus cuda when available")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (collectors step envs on one)")
    p.add_argument("--seconds", type=float, default=1.0, help="minimum timed duration per configuration")
    p.add_argument("--drawings", type=int, default=50, help="reference drawings per paper train category")
    p.add_argument("--total-strokes", type=int, default=150, help="episode length (resets happen inside the loop)")
    return p


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _timed(run: Callable[[int], None], seconds: float, sync: Callable[[], None] = lambda: None) -> tuple[int, float, float]:
    """Run ``run(steps)`` with doubling step counts until one call lasts ``seconds``: (steps, wall s, CPU s)."""
    run(20)
    sync()
    steps = 20
    while True:
        start, start_cpu = time.perf_counter(), time.process_time()
        run(steps)
        sync()
        elapsed, cpu_time = time.perf_counter() - start, time.process_time() - start_cpu
        if elapsed >= seconds:
            return steps, elapsed, cpu_time
        steps = max(2 * steps, int(1.2 * steps * seconds / max(elapsed, 1e-6)))


def _figures(name: str, batch: int, device: str, canvas_size: int, timing: tuple[int, float, float]) -> dict:
    steps, elapsed, cpu_time = timing
    return {
        "env": name,
        "batch": batch,
        "device": device,
        "canvas_size": canvas_size,
        "steps_per_s": steps * batch / elapsed,
        "ms_per_step": 1e3 * elapsed / steps,
        "steps_per_cpu_s": steps * batch / cpu_time,
        "peak_rss_mib": _peak_rss_mib(),
    }


def _time_env(references, batch: int, device: str, args, canvas_size: int) -> dict:
    env = SketchEnv(
        references,
        batch_size=batch,
        device=device,
        pixel_strokes=args.total_strokes,
        total_strokes=args.total_strokes,
        seed=0,
        canvas_size=canvas_size,
    )
    generator = torch.Generator(device=device).manual_seed(0)
    cuda = device.startswith("cuda")
    if cuda:
        torch.cuda.reset_peak_memory_stats(device)
    td = env.reset()

    def run(steps: int) -> None:
        nonlocal td
        for _ in range(steps):
            td.set("action", torch.randint(env.NUM_ACTIONS, (batch,), generator=generator, device=device))
            _, td = env.step_and_maybe_reset(td)

    figures = _figures("SketchEnv", batch, device, canvas_size, _timed(run, args.seconds, torch.cuda.synchronize if cuda else lambda: None))
    if cuda:
        figures["peak_cuda_mib"] = torch.cuda.max_memory_allocated(device) / 2**20
    return figures


def _time_vector_env(references, num_envs: int, args) -> dict:
    envs = gym.make_vec(GYM_ID, num_envs=num_envs, references=references, total_strokes=args.total_strokes)
    rng = np.random.default_rng(0)
    envs.reset(seed=0)

    def run(steps: int) -> None:
        for _ in range(steps):
            envs.step(rng.integers(0, envs.single_action_space.n, num_envs))

    return _figures("gym make_vec", num_envs, "cpu", envs.canvas_size, _timed(run, args.seconds))


def _time_single_gym_env(references, args) -> dict:
    env = gym.make(GYM_ID, references=references, total_strokes=args.total_strokes)
    rng = np.random.default_rng(0)
    env.reset(seed=0)

    def run(steps: int) -> None:
        for action in rng.integers(0, env.action_space.n, steps).tolist():
            if env.step(action)[2]:
                env.reset()

    return _figures("gym make", 1, "cpu", env.unwrapped.canvas_size, _timed(run, args.seconds))


def _print(row: dict) -> None:
    cuda = f"  peak cuda {row['peak_cuda_mib']:8.1f} MiB" if "peak_cuda_mib" in row else ""
    print(
        f"{row['env']:>12}  {row['device']:>4}  M={row['canvas_size']:<4d} B={row['batch']:<5d} {row['steps_per_s']:>13,.0f} steps/s"
        f"  {row['ms_per_step']:8.3f} ms/step  ({row['steps_per_cpu_s']:>13,.0f} per CPU s)  peak rss {row['peak_rss_mib']:8.1f} MiB{cuda}"
    )


def run(args: argparse.Namespace) -> dict:
    torch.set_num_threads(args.threads)
    devices = args.devices or (["cpu"] + (["cuda"] if torch.cuda.is_available() else []))
    drawings = [d for c in PAPER_TRAIN_CATEGORIES for d in load_category(None, c, limit=args.drawings)]
    print(f"random actions, resets included, {len(drawings)} references, {args.threads} thread(s)")
    references = {size: build_references(drawings, PAPER_CATEGORIES, canvas_size=size) for size in {84, *args.canvas_sizes}}
    rows, by_size, gym_rows = [], [], []
    print("SketchEnv.step_and_maybe_reset:")
    for device in devices:
        for batch in args.batch:
            rows.append(_time_env(references[84], batch, device, args, 84))
            _print(rows[-1])
    print(f"flat in M (B={args.canvas_batch}):")
    for device in devices:
        for size in args.canvas_sizes:
            by_size.append(_time_env(references[size], args.canvas_batch, device, args, size))
            _print(by_size[-1])
    if 84 in args.canvas_sizes:
        base = next(row["ms_per_step"] for row in by_size if row["canvas_size"] == 84 and row["device"] == devices[0])
        ratios = ", ".join(f"M={row['canvas_size']}: {row['ms_per_step'] / base:.2f}x" for row in by_size if row["device"] == devices[0])
        print(f"step time / M=84's ({devices[0]}): {ratios}")
    print("Gymnasium:")
    for num_envs in args.vector_envs:
        gym_rows.append(_time_vector_env(references[84], num_envs, args))
        _print(gym_rows[-1])
    if args.gym_single:
        gym_rows.append(_time_single_gym_env(references[84], args))
        _print(gym_rows[-1])
    return {"env": rows, "env_canvas_size": by_size, "gym": gym_rows, "threads": args.threads}
