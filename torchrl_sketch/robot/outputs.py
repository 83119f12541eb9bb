"""Files a robot execution leaves behind: SVG strokes, CSV paths, joint trajectories, video and contact sheet."""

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
        (f'<svg xmlns="http://www.w3.org/2000/svg" width="{side_mm:.1f}mm" height="{side_mm:.1f}mm" '
         f'viewBox="-0.5 -0.5 {canvas_size} {canvas_size}">'),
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
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt=["%d", "%.3f", "%.3f", "%d"] + ["%.6f"] * 7)


def write_joint_csv(path: Path, q: np.ndarray, joint_names: list[str]) -> None:
    """IK joint trajectory, one row per path point, degrees."""
    rows = np.column_stack([np.arange(len(q)), np.rad2deg(q)])
    np.savetxt(path, rows, delimiter=",", header="index," + ",".join(f"{n}_deg" for n in joint_names), comments="", fmt=["%d"] + ["%.4f"] * q.shape[1])


CONTACT_SHEET_FRAMES = 8
GIF_SCALE = 0.5  # the GIF is a light preview; the MP4 has the full resolution


def key_frame_indices(count: int, keys: int = CONTACT_SHEET_FRAMES) -> list[int]:
    """``keys`` frame indices spread evenly from the first to the last (the finished drawing)."""
    return sorted({int(round(i)) for i in np.linspace(0, count - 1, min(keys, count))})


def save_video(frames: list[np.ndarray], out_dir: Path, fps: float) -> dict[str, str]:
    """``execution.mp4`` (H.264), ``execution.gif`` (half size), ``contact_sheet.png`` and ``frames/key_*.png``.

    Returns the written file names by kind (for ``metrics.json``).
    """
    import cv2
    import imageio.v2 as imageio

    out_dir = Path(out_dir)
    height, width = frames[0].shape[:2]
    with imageio.get_writer(out_dir / "execution.mp4", fps=fps, codec="libx264", quality=8, pixelformat="yuv420p",
                            macro_block_size=2, ffmpeg_log_level="error") as writer:
        for frame in frames:
            writer.append_data(frame)
    small = [cv2.resize(frame, (int(width * GIF_SCALE), int(height * GIF_SCALE)), interpolation=cv2.INTER_AREA) for frame in frames]
    imageio.mimsave(out_dir / "execution.gif", small, duration=1.0 / fps, loop=0)
    keys = key_frame_indices(len(frames))
    (out_dir / "frames").mkdir(exist_ok=True)
    for index in keys:
        imageio.imwrite(out_dir / "frames" / f"key_{index:04d}.png", frames[index])
    imageio.imwrite(out_dir / "contact_sheet.png", contact_sheet([frames[i] for i in keys], [i / fps for i in keys]))
    return {"video": "execution.mp4", "gif": "execution.gif", "contact_sheet": "contact_sheet.png"}


def contact_sheet(frames: list[np.ndarray], times: list[float], columns: int = 2) -> np.ndarray:
    """Key frames in a grid, each stamped with its simulated time."""
    import cv2

    height, width = frames[0].shape[:2]
    rows = -(-len(frames) // columns)
    sheet = np.full((rows * height, columns * width, 3), 255, np.uint8)
    for k, (frame, seconds) in enumerate(zip(frames, times)):
        tile = frame.copy()
        cv2.putText(tile, f"t = {seconds:.1f} s", (width - 150, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (20, 20, 20), 2, cv2.LINE_AA)
        row, column = divmod(k, columns)
        sheet[row * height:(row + 1) * height, column * width:(column + 1) * width] = tile
    return sheet
