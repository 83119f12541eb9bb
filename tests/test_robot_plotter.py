"""``python -m torchrl_sketch.execute robot=plotter``: the agent's strokes as SVG, HPGL and G-code a plotter reads.

Each file is read back on its own (SVG by vpype; HPGL's PU/PD and the G-code's moves and pen commands by
the small readers below) and must hold the strokes the agent drew: the same count, in the same order,
with the same lengths on paper.
"""

from __future__ import annotations

import itertools
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import vpype as vp
from hydra.errors import ConfigCompositionException
from test_robot_execute import NO_VULKAN, _line_drawing_png

from torchrl_sketch.config import ConfigError, compose_config
from torchrl_sketch.robot.outputs import pen_down_strokes
from torchrl_sketch.runs import REPO_ROOT

MM = vp.convert_length("mm")


# ------------------------------------------------------------------------------ file readers
def svg_strokes(path: Path) -> tuple[list[np.ndarray], tuple[float, float]]:
    """Polylines ``[n, 2]`` in mm and the page size (mm) of an SVG, as vpype reads it."""
    lines, width, height = vp.read_svg(str(path), quantization=0.01)
    return [np.column_stack([line.real, line.imag]) / MM for line in lines], (width / MM, height / MM)


def hpgl_strokes(path: Path, unit_mm: float) -> list[np.ndarray]:
    """Pen-down polylines (mm) of absolute HP-GL: ``PU x,y;`` moves the lifted pen, ``PD x,y,...;`` draws."""
    strokes, position = [], None
    for command in path.read_text().split(";"):
        command = command.strip()
        assert not command.startswith("PR"), "expected absolute coordinates"
        if command[:2] not in ("PU", "PD"):
            continue  # IN, DF, VS, PS, SP: set-up, speed, pen choice
        numbers = [float(value) for value in re.findall(r"-?\d+(?:\.\d+)?", command[2:])]
        points = np.asarray(numbers).reshape(-1, 2) * unit_mm
        if command.startswith("PU") and len(points):
            position = points[-1]
        elif command.startswith("PD") and len(points):
            strokes.append(np.vstack([position, points]))
            position = points[-1]
    return strokes


def gcode_strokes(path: Path, pen_down: str, pen_up: str) -> tuple[list[np.ndarray], list[float]]:
    """Pen-down polylines (mm) of G-code and the feed rates of its drawing moves."""
    strokes, position, current, feeds = [], None, None, []
    for line in path.read_text().splitlines():
        if line == pen_down:
            current = [position]
        elif line == pen_up:
            if current:
                strokes.append(np.asarray(current))
            current = None
        elif re.match(r"G[01] ", line):
            words = dict(re.findall(r"([XYF])(-?\d+(?:\.\d+)?)", line))
            position = np.array([float(words["X"]), float(words["Y"])])
            if current is not None:
                current.append(position)
                feeds.append(float(words["F"]))
    return strokes, feeds


def lengths(strokes: list[np.ndarray]) -> np.ndarray:
    return np.array([np.linalg.norm(np.diff(stroke, axis=0), axis=1).sum() for stroke in strokes])


def assert_same_strokes(read: list[np.ndarray], expected_lengths: np.ndarray, what: str) -> None:
    """Same count, and each stroke's length in order within 1% (a fraction of a mm for the shortest)."""
    assert len(read) == len(expected_lengths), what
    assert lengths(read).sum() == pytest.approx(expected_lengths.sum(), rel=0.01), what
    assert np.allclose(lengths(read), expected_lengths, rtol=0.01, atol=0.1), what


def check_plot_files(run_dir: Path, config) -> dict:
    """Read the three files of ``run_dir`` back; each holds the agent's strokes in its order, on the paper."""
    metrics = json.loads((run_dir / "metrics.json").read_text())
    waypoints = np.asarray(json.loads((run_dir / "waypoints.json").read_text())["waypoints"])
    agent_strokes = pen_down_strokes(waypoints)
    expected = lengths(agent_strokes) * metrics["mm_per_canvas_px"]  # the agent's strokes, scaled to the paper
    assert metrics["strokes"] == len(agent_strokes) and metrics["drawn_length_mm"] == pytest.approx(expected.sum())

    svg, (width, height) = svg_strokes(run_dir / "plot.svg")
    assert [width, height] == pytest.approx(metrics["paper_size_mm"], abs=0.01)
    assert_same_strokes(svg, expected, "plot.svg")
    points, margin = np.concatenate(svg), config.robot.plot.margin_mm
    assert points.min(0) == pytest.approx(np.maximum(margin, points.min(0)), abs=1e-3)  # inside the margin ...
    assert points.max(0) == pytest.approx(np.minimum(np.array([width, height]) - margin, points.max(0)), abs=1e-3)
    filled = (points.max(0) - points.min(0)) / (np.array([width, height]) - 2 * margin)
    assert filled.max() == pytest.approx(1.0, abs=1e-5)  # ... and filling it along one side (aspect kept)
    assert metrics["drawing_size_mm"] == pytest.approx((points.max(0) - points.min(0)).tolist(), abs=1e-3)

    assert_same_strokes(hpgl_strokes(run_dir / "plot.hpgl", 0.025), expected, "plot.hpgl")
    gcode = config.robot.plot.gcode
    strokes, feeds = gcode_strokes(run_dir / "plot.gcode", gcode.pen_down[0], gcode.pen_up[0])
    assert_same_strokes(strokes, expected, "plot.gcode")
    assert set(feeds) == {gcode.draw_feed_mm_min}
    # G-code's Y runs up from the paper's bottom edge: the SVG's first point, mirrored
    assert strokes[0][0] == pytest.approx([svg[0][0, 0], height - svg[0][0, 1]], abs=1e-3)
    return metrics


# --------------------------------------------------------------------------------- the command
def test_a_png_sketch_becomes_svg_hpgl_and_gcode_that_read_back_to_the_agents_strokes(tmp_path):
    png, run_dir = tmp_path / "house.png", tmp_path / "run"
    _line_drawing_png(png)
    env = {key: value for key, value in os.environ.items() if key != "QUICKDRAW_ROOT"}
    env |= {"VK_ICD_FILENAMES": NO_VULKAN, "OMP_NUM_THREADS": "1"}  # no Vulkan device is needed
    result = subprocess.run([sys.executable, "-X", "importtime", "-m", "torchrl_sketch.execute", "robot=plotter", f"sketch.file={png}",
                             f"hydra.run.dir={run_dir}"], cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=900, check=False)
    assert result.returncode == 0, result.stderr[-3000:]
    metrics = check_plot_files(run_dir, compose_config("execute", ["robot=plotter"]))
    assert metrics["sketch"].startswith("house.png") and metrics["source"] == "agent" and metrics["robot"] == "plotter"
    assert metrics["linesort"] is False and metrics["pen_up_travel_mm"] == metrics["pen_up_travel_agent_order_mm"]
    assert metrics["paper"] == "a4" and metrics["paper_size_mm"] == [210.0, 297.0]
    assert "metrics:" in result.stdout  # vpype leaves the run's log level as it was
    assert (run_dir / "waypoints.png").is_file() and (run_dir / "run_info.json").is_file()
    imported = {line.rsplit("|", 1)[-1].strip() for line in result.stderr.splitlines() if line.startswith("import time:")}
    assert "vpype" in imported and not {"sapien", "torchrl_sketch.robot.scene"} & imported  # no simulator behind a plotter


def test_the_default_sketch_on_landscape_a3_reads_back_to_the_agents_strokes(tmp_path):
    from torchrl_sketch.execute import run

    config = compose_config("execute", ["robot=plotter", "robot.plot.paper=a3", "robot.plot.orientation=landscape",
                                        "robot.plot.margin_mm=30", "robot.plot.gcode.draw_feed_mm_min=900"])
    metrics = run(config, tmp_path)
    assert metrics["sketch"].startswith("wine bottle #0") and metrics["moves"] == 150
    assert metrics["paper_size_mm"] == [420.0, 297.0]
    check_plot_files(tmp_path, config)


def zigzag_waypoints(path):
    """Three horizontal lines drawn top, bottom, middle: an order with pen-up travel to spare."""
    rows, position = [[10, 10, 0]], (10, 10)

    def move(x, y, pen):
        nonlocal position
        while position != (x, y):
            dx, dy = (max(-5, min(5, t - p)) for t, p in zip((x, y), position))
            position = (position[0] + dx, position[1] + dy)
            rows.append([*position, pen])

    for y in (10, 70, 40):
        move(10, y, 0)
        move(70, y, 1)
    path.write_text(json.dumps({"canvas_size": 84, "waypoints": rows}))
    return path


def test_linesort_reorders_the_same_strokes_for_less_pen_up_travel(tmp_path):
    from torchrl_sketch.execute import run

    waypoints = f"waypoints={zigzag_waypoints(tmp_path / 'zigzag.json')}"
    agent = run(compose_config("execute", ["robot=plotter", waypoints]), tmp_path / "agent")
    sorted_ = run(compose_config("execute", ["robot=plotter", "robot.plot.linesort=true", waypoints]), tmp_path / "sorted")
    assert sorted_["linesort"] is True and sorted_["pen_up_travel_mm"] == sorted_["pen_up_travel_linesort_mm"]
    assert sorted_["pen_up_travel_mm"] < agent["pen_up_travel_mm"]
    assert sorted_["pen_up_travel_agent_order_mm"] == pytest.approx(agent["pen_up_travel_mm"])
    svg_agent, _ = svg_strokes(tmp_path / "agent" / "plot.svg")
    svg_sorted, _ = svg_strokes(tmp_path / "sorted" / "plot.svg")
    assert len(svg_sorted) == len(svg_agent)
    assert sorted(lengths(svg_sorted).round(3)) == pytest.approx(sorted(lengths(svg_agent).round(3)), abs=1e-3)
    travel = sum(np.linalg.norm(b[0] - a[-1]) for a, b in itertools.pairwise(svg_sorted))
    assert travel == pytest.approx(sorted_["pen_up_travel_mm"], rel=1e-3)  # the metric is the file's travel


def test_a_vintage_hpgl_device_writes_in_its_own_units_and_custom_paper_is_honoured(tmp_path):
    from torchrl_sketch.execute import run

    config = compose_config("execute", ["robot=plotter", "policy=expert", "robot.plot.paper=a4",
                                        "robot.plot.orientation=landscape", "robot.plot.hpgl.device=hp7475a",
                                        "robot.plot.hpgl.velocity_cm_s=20"])
    metrics = run(config, tmp_path / "hp")
    hpgl = (tmp_path / "hp" / "plot.hpgl").read_text()
    assert hpgl.startswith("IN;DF;VS20;") and metrics["hpgl_device"] == "hp7475a"
    unit_mm = vp.config_manager.get_plotter_config("hp7475a").plotter_unit_length / MM
    assert lengths(hpgl_strokes(tmp_path / "hp" / "plot.hpgl", unit_mm)).sum() == pytest.approx(metrics["drawn_length_mm"], rel=0.01)

    custom = run(compose_config("execute", ["robot=plotter", "robot.plot.paper=custom", "robot.plot.size_mm=[300,100]",
                                            "robot.plot.margin_mm=5"]), tmp_path / "custom")
    assert custom["paper_size_mm"] == [100.0, 300.0]  # turned to the default portrait orientation
    _, page = svg_strokes(tmp_path / "custom" / "plot.svg")
    assert page == pytest.approx((100.0, 300.0))


# -------------------------------------------------------------------------------- bad settings
@pytest.mark.parametrize("override, allowed", [
    ("robot.plot.paper=b5", "a3, a4, a5, letter, custom"),
    ("robot.plot.orientation=upright", "portrait, landscape"),
    ("robot.plot.hpgl.device=hp9999", "generic, hp7475a, hp7440a, hp7550, dxy, sketchmate, artisan, dmp_161"),
])
def test_an_unknown_paper_orientation_or_hpgl_dialect_fails_at_composition_naming_the_allowed_values(override, allowed):
    with pytest.raises(ConfigCompositionException) as error:
        compose_config("execute", ["robot=plotter", override])
    message = str(error.value.__cause__)
    assert override.split("=")[1] in message and allowed in message


def test_paper_margin_and_device_mismatches_fail_at_composition_saying_what_is_expected():
    with pytest.raises(ConfigError) as error:
        compose_config("execute", ["robot=plotter", "robot.plot.paper=custom", "robot.plot.gcode.draw_feed_mm_min=0"])
    assert "robot.plot.size_mm=None: robot.plot.paper=custom expects [width, height] in mm" in str(error.value)
    assert "robot.plot.gcode.draw_feed_mm_min=0.0: expected a number > 0" in str(error.value)
    with pytest.raises(ConfigError, match=r"robot.plot.margin_mm=80.0: leaves no room on a5 paper \(148 x 210 mm\)"):
        compose_config("execute", ["robot=plotter", "robot.plot.paper=a5", "robot.plot.margin_mm=80"])
    with pytest.raises(ConfigError, match=r"robot.plot.size_mm=\[100.0, 100.0\] with robot.plot.paper=a4: expected size_mm=null"):
        compose_config("execute", ["robot=plotter", "robot.plot.size_mm=[100,100]"])
    with pytest.raises(ConfigError, match=r"robot.plot.hpgl.device=hp7440a has no a3 paper \(its papers: a4\)"):
        compose_config("execute", ["robot=plotter", "robot.plot.paper=a3", "robot.plot.hpgl.device=hp7440a"])


@pytest.mark.parametrize("waypoints, message", [
    ([[10, 10, 0], [20, 20, 0]], "the waypoints hold no pen-down move: there is nothing to plot"),
    ([[10, 10, 0], [10, 10, 1]], r"every pen-down move of the waypoints is at the point \[10, 10\]"),
])
def test_waypoints_with_nothing_to_scale_are_refused_saying_why(tmp_path, waypoints, message):
    from torchrl_sketch.execute import run

    path = tmp_path / "waypoints.json"
    path.write_text(json.dumps({"canvas_size": 84, "waypoints": waypoints}))
    with pytest.raises(ValueError, match=message):
        run(compose_config("execute", ["robot=plotter", f"waypoints={path}"]), tmp_path / "run")
    assert not (tmp_path / "run" / "plot.svg").exists()
