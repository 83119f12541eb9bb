"""An arm in SAPIEN: physics speed of a whole sketch, the cost of a camera frame, and board=auto's search.

``python -m torchrl_sketch.bench robot [--json FILE] [--arm teo] [--category flower] [--index 0] [--repeats 3]
[--frames 20] [--board-arms teo panda xarm_lite6]``

The expert's plan of a real Quick, Draw! drawing (``conf/execute.yaml`` with ``arm=<--arm>``: the
robot setup of :func:`torchrl_sketch.robot.setup.build`, IK and timing included once) is executed
physics-only ``--repeats`` times (contact reports on, as in ``execute``); the median wall time gives
physics steps/s and the real-time factor. With a Vulkan device, ``--frames`` frames of the arm's
camera views are then rendered at poses along the path (the first, which compiles shaders, is timed
apart) and the median milliseconds per frame and per view are printed. Last, ``board=auto`` searches
a board pose for each of ``--board-arms`` (CPU seconds of the search, the pose it found).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numpy as np
import torch


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m torchrl_sketch.bench robot", description=__doc__)
    p.add_argument("--category", default="flower", help="Quick, Draw! category of the drawing")
    p.add_argument("--index", type=int, default=0, help="drawing index in the category file")
    p.add_argument("--repeats", type=int, default=3, help="physics-only executions (median)")
    p.add_argument("--frames", type=int, default=20, help="rendered frames (median), 0 to skip rendering")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    p.add_argument("--arm", default="teo", help="the arm of conf/arm/ that draws")
    p.add_argument("--board-arms", nargs="*", default=["teo", "panda", "xarm_lite6"],
                   help="arms whose board=auto search is timed (none: skip)")
    return p


def run(args) -> dict:
    from torchrl_sketch.config import compose_config
    from torchrl_sketch.execute import expert_waypoints, reference_drawing
    from torchrl_sketch.robot.scene import DrawingScene, render_device_error
    from torchrl_sketch.robot.setup import build

    torch.set_num_threads(args.threads)
    cfg = compose_config("execute", [f"arm={args.arm}", f"sketch.category={args.category}", f"sketch.index={args.index}"])
    drawing, label = reference_drawing(cfg)
    setup = build(cfg)
    plan = setup.plan(expert_waypoints(drawing, cfg))
    q, targets, sim, gridmap = plan.ik.q.detach().numpy(), plan.targets, setup.sim, setup.gridmap

    walls, execution = [], None
    for _ in range(args.repeats):
        scene = DrawingScene(gridmap, dataclasses.replace(sim, render="off"), setup.spec)
        start = time.perf_counter()
        execution = scene.execute(plan.trajectory)
        walls.append(time.perf_counter() - start)
    wall = statistics.median(walls)
    steps = len(execution.times)
    figures = {
        "arm": args.arm,
        "sketch": label,
        "path_points": len(targets),
        "physics_steps": steps,
        "simulated_s": execution.duration,
        "physics_wall_s": wall,
        "physics_steps_per_s": steps / wall,
        "real_time_factor": execution.duration / wall,
        "threads": args.threads,
    }
    print(f"{setup.spec.description} draws {label}: {len(targets)} path points, {steps} physics steps ({execution.duration:.1f} s simulated)")
    print(f"  physics only   {wall:6.2f} s wall (median of {args.repeats})  {steps / wall:8.0f} steps/s  "
          f"{execution.duration / wall:5.1f}x real time")

    device_error = render_device_error()
    if args.frames and device_error is None:
        scene = DrawingScene(gridmap, dataclasses.replace(sim, render="on"), setup.spec)
        poses = np.linspace(0, len(q) - 1, args.frames + 1).round().astype(int)
        times = []
        for index in poses:
            scene.robot.set_qpos(q[index].astype(np.float32))
            start = time.perf_counter()
            frame = scene.capture()
            times.append(time.perf_counter() - start)
        per_frame = statistics.median(times[1:])
        views = len(setup.spec.views)
        figures.update(frame_size=list(frame.shape[1::-1]), views=views, first_frame_s=times[0],
                       render_ms_per_frame=per_frame * 1e3, render_ms_per_view=per_frame * 1e3 / views)
        print(f"  rendering      {views} views of {sim.camera_width}x{sim.camera_height} -> {frame.shape[1]}x{frame.shape[0]} "
              f"frames: {per_frame * 1e3:6.1f} ms/frame ({per_frame * 1e3 / views:.1f} ms/view, median of "
              f"{args.frames}); first frame {times[0]:.1f} s (shader compilation)")
    elif args.frames:
        figures["render_note"] = device_error
        print(f"  rendering      skipped: no Vulkan device ({device_error})")
    figures["board_auto"] = board_search(args.board_arms)
    return {"robot": figures}


def board_search(arms: list[str]) -> dict:
    """CPU seconds of ``board=auto`` for each arm and the pose it found."""
    from torchrl_sketch.config import compose_config
    from torchrl_sketch.robot.setup import build

    found = {}
    for arm in arms:
        cfg = compose_config("execute", ["robot=kinematic", f"arm={arm}", "board=auto"])
        start = time.process_time()
        board = build(cfg).board
        seconds = time.process_time() - start
        found[arm] = {"cpu_s": seconds, **board}
        print(f"  board=auto     {arm:<11} {seconds:5.2f} s CPU  {board['orientation']} board at {board['centre']} "
              f"({board['feasible']} of {board['candidates']} candidates reachable)")
    return found
