"""Files a robot execution leaves behind: plots, SVG strokes, CSV paths, joint trajectories, video."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from torchrl_sketch.robot.gridmap import Gridmap


def plot_waypoints(reference: np.ndarray, canvas: np.ndarray, waypoints: np.ndarray, path: Path, title: str = "") -> None:
    """Reference | commanded canvas | waypoints coloured purple (first) to red (last), pen-up moves dotted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LinearSegmentedColormap

    colours = LinearSegmentedColormap.from_list("purple_red", ["#6a0dad", "#ff0000"])
    figure, axes = plt.subplots(1, 3, figsize=(10.5, 3.8))
    for axis, image, name in zip(axes[:2], (reference, canvas), ("reference", "canvas (commanded)")):
        axis.imshow(1 - image, cmap="gray", vmin=0, vmax=1)
        axis.set_title(name)
    size = reference.shape[-1]
    axis = axes[2]
    count = max(1, len(waypoints) - 1)
    for k in range(1, len(waypoints)):
        (x0, y0, _), (x1, y1, down) = waypoints[k - 1], waypoints[k]
        axis.plot([x0, x1], [y0, y1], color=colours(k / count), linewidth=1.6 if down else 0.8, linestyle="-" if down else ":")
    axis.scatter(waypoints[:, 0], waypoints[:, 1], c=np.arange(len(waypoints)), cmap=colours, s=6, zorder=3)
    axis.set_xlim(-0.5, size - 0.5)
    axis.set_ylim(size - 0.5, -0.5)
    axis.set_aspect("equal")
    axis.set_title(f"waypoints ({len(waypoints) - 1} moves)")
    for axis in axes:
        axis.set_xticks([])
        axis.set_yticks([])
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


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
