"""Files a robot execution leaves behind: SVG strokes, CSV paths, joint trajectories, video."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from torchrl_sketch.robot.gridmap import Gridmap


def pen_down_strokes(waypoints: np.ndarray) -> list[np.ndarray]:
    """Polylines ``[n, 2]`` of the drawing moves (consecutive pen-down rows, with the point they start from)."""
    strokes, current = [], []
    for k in range(1, len(waypoints)):
        if waypoints[k, 2]:
            if not current:
                current = [waypoints[k - 1, :2]]
            current.append(waypoints[k, :2])
        elif current:
            strokes.append(np.asarray(current))
            current = []
    if current:
        strokes.append(np.asarray(current))
    return strokes


def write_svg(waypoints: np.ndarray, path: Path, canvas_size: int, cell_size: float) -> None:
    """The drawn strokes as SVG polylines in canvas pixels, sized in millimetres on the board."""
    side_mm = canvas_size * cell_size * 1e3
    lines = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{side_mm:.1f}mm" height="{side_mm:.1f}mm" '
        f'viewBox="-0.5 -0.5 {canvas_size} {canvas_size}">',
        f'<rect x="-0.5" y="-0.5" width="{canvas_size}" height="{canvas_size}" fill="white"/>',
    ]
    for stroke in pen_down_strokes(waypoints):
        points = " ".join(f"{x},{y}" for x, y in stroke)
        lines.append(f'<polyline points="{points}" fill="none" stroke="black" stroke-width="1" stroke-linecap="round" stroke-linejoin="round"/>')
    lines.append("</svg>")
    Path(path).write_text("\n".join(lines) + "\n")


def write_end_effector_csv(path: Path, pen_states: np.ndarray, targets: np.ndarray, reached: np.ndarray, gridmap: Gridmap) -> None:
    """Commanded marker-tip path: canvas point, pen state, root-frame target and IK-reached tip (m)."""
    _, height = gridmap.to_canvas(reached)
    rows = np.column_stack([np.arange(len(targets)), pen_states, targets, reached, height])
    header = "index,canvas_x,canvas_y,on_board,target_x,target_y,target_z,tip_x,tip_y,tip_z,tip_height"
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt=["%d", "%d", "%d", "%d"] + ["%.6f"] * 7)


def write_joint_csv(path: Path, q: np.ndarray, joint_names: list[str]) -> None:
    """IK joint trajectory, one row per path point, degrees."""
    rows = np.column_stack([np.arange(len(q)), np.rad2deg(q)])
    np.savetxt(path, rows, delimiter=",", header="index," + ",".join(f"{n}_deg" for n in joint_names), comments="", fmt=["%d"] + ["%.4f"] * q.shape[1])


def save_frames(frames: list[np.ndarray], folder: Path, fps: float) -> Path | None:
    """Camera frames as numbered PNGs plus an animated GIF; returns the GIF path (None without frames)."""
    import imageio.v2 as imageio

    if not frames:
        return None
    folder.mkdir(parents=True, exist_ok=True)
    for k, frame in enumerate(frames):
        imageio.imwrite(folder / f"frame_{k:04d}.png", frame)
    gif = folder.parent / "execution.gif"
    imageio.mimsave(gif, frames, duration=1.0 / fps, loop=0)
    return gif
