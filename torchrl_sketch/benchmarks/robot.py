"""TEO in SAPIEN: physics speed of a whole sketch and the cost of a camera frame.

``python -m torchrl_sketch.bench robot [--json FILE] [--category flower] [--index 0] [--repeats 3] [--frames 20]``

The expert's plan of a real Quick, Draw! drawing (``conf/execute.yaml``'s robot settings, IK included
once) is executed physics-only ``--repeats`` times (contact reports on, as in ``execute``); the
median wall time gives physics steps/s and the real-time factor. With a Vulkan device, ``--frames``
frames of the configured camera views are then rendered at poses along the path (the first, which
compiles shaders, is timed apart) and the median milliseconds per frame and per view are printed.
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
    return p


def run(args) -> dict:
    from torchrl_sketch.config import compose_config
    from torchrl_sketch.execute import (expert_waypoints, make_gridmap, make_ik_config, make_sim_config, plan,
                                        reference_drawing, resolve_path)
    from torchrl_sketch.robot.kinematics import TeoArm
    from torchrl_sketch.robot.scene import DrawingScene, render_device_error

    torch.set_num_threads(args.threads)
    cfg = compose_config("execute", [f"sketch.category={args.category}", f"sketch.index={args.index}"])
    drawing, label = reference_drawing(cfg)
    gridmap, arm = make_gridmap(cfg.robot), TeoArm(resolve_path(cfg.robot.urdf))
    _, targets, ik = plan(expert_waypoints(drawing, cfg), gridmap, arm, make_ik_config(cfg.robot), cfg.robot.gridmap.retreat)
    q = ik.q.detach().numpy()
    sim = make_sim_config(cfg.robot)

    walls, execution = [], None
    for _ in range(args.repeats):
        scene = DrawingScene(gridmap, dataclasses.replace(sim, render="off"), arm.urdf_path)
        start = time.perf_counter()
        execution = scene.execute(q, targets)
        walls.append(time.perf_counter() - start)
    wall = statistics.median(walls)
    steps = len(execution.times)
    figures = {
        "sketch": label,
        "path_points": len(targets),
        "physics_steps": steps,
        "simulated_s": execution.duration,
        "physics_wall_s": wall,
        "physics_steps_per_s": steps / wall,
        "real_time_factor": execution.duration / wall,
        "threads": args.threads,
    }
    print(f"TEO draws {label}: {len(targets)} path points, {steps} physics steps ({execution.duration:.1f} s simulated)")
    print(f"  physics only   {wall:6.2f} s wall (median of {args.repeats})  {steps / wall:8.0f} steps/s  "
          f"{execution.duration / wall:5.1f}x real time")

    device_error = render_device_error()
    if args.frames and device_error is None:
        scene = DrawingScene(gridmap, dataclasses.replace(sim, render="on"), arm.urdf_path)
        poses = np.linspace(0, len(q) - 1, args.frames + 1).round().astype(int)
        times = []
        for index in poses:
            scene.robot.set_qpos(q[index].astype(np.float32))
            start = time.perf_counter()
            frame = scene.capture()
            times.append(time.perf_counter() - start)
        per_frame = statistics.median(times[1:])
        figures.update(frame_size=list(frame.shape[1::-1]), views=len(sim.views), first_frame_s=times[0],
                       render_ms_per_frame=per_frame * 1e3, render_ms_per_view=per_frame * 1e3 / len(sim.views))
        print(f"  rendering      {len(sim.views)} views of {sim.camera_width}x{sim.camera_height} -> {frame.shape[1]}x{frame.shape[0]} "
              f"frames: {per_frame * 1e3:6.1f} ms/frame ({per_frame * 1e3 / len(sim.views):.1f} ms/view, median of "
              f"{args.frames}); first frame {times[0]:.1f} s (shader compilation)")
    elif args.frames:
        figures["render_note"] = device_error
        print(f"  rendering      skipped: no Vulkan device ({device_error})")
    return {"robot": figures}
