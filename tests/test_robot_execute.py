"""``python -m torchrl_sketch.execute`` as a user runs it: no Vulkan, a bare clone, their own sketch, bad overrides."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from hydra.errors import ConfigCompositionException

from torchrl_sketch.config import ConfigError, compose_config
from torchrl_sketch.runs import REPO_ROOT

NO_VULKAN = "/nonexistent/vulkan/icd.json"  # the Vulkan loader then finds no device


def _execute(args: list[str], cwd: Path = REPO_ROOT, env_changes: dict | None = None, timeout: int = 300):
    env = {key: value for key, value in os.environ.items() if key != "QUICKDRAW_ROOT"} | (env_changes or {})
    env.setdefault("OMP_NUM_THREADS", "1")
    return subprocess.run([sys.executable, "-m", "torchrl_sketch.execute", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout, check=False)


def _data_root_env() -> dict:
    root = os.environ.get("QUICKDRAW_ROOT")
    return {"QUICKDRAW_ROOT": root} if root else {}


# ------------------------------------------------------------------------------------- no Vulkan
def test_sapien_run_without_a_vulkan_device_simulates_and_says_it_skipped_rendering(tmp_path):
    run_dir = tmp_path / "run"
    result = _execute(["robot=sapien", "max_moves=40", f"hydra.run.dir={run_dir}"],
                      env_changes={"VK_ICD_FILENAMES": NO_VULKAN, **_data_root_env()})
    assert result.returncode == 0, result.stderr[-3000:]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["rendered"] is False and "no Vulkan device" in metrics["render_note"]
    assert "install-cpu-vulkan" in metrics["render_note"]
    assert "camera rendering skipped" in result.stdout  # the log says so
    assert metrics["similarity_to_commanded"] >= 0.9 and metrics["collisions"] == 0
    for name in ("executed_84.png", "execution.npz", "joint_trajectory.csv", "trajectory.json", "board.json", "run_info.json"):
        assert (run_dir / name).is_file(), name
    assert not list(run_dir.glob("*.mp4")) and not list(run_dir.glob("*.gif"))


def test_render_on_without_a_vulkan_device_fails_before_any_work(tmp_path):
    result = _execute(["robot=sapien", "robot.sim.render=on", f"hydra.run.dir={tmp_path / 'run'}"],
                      env_changes={"VK_ICD_FILENAMES": NO_VULKAN, **_data_root_env()})
    assert result.returncode != 0
    assert "robot.sim.render=on" in result.stderr and "install-cpu-vulkan" in result.stderr
    assert "lavapipe" in result.stderr
    assert "IK (" not in result.stdout and not (tmp_path / "run" / "metrics.json").exists()


# ------------------------------------------------------------------------------------ bare clone
def test_demo_runs_from_a_bare_clone_with_the_packaged_sample(tmp_path):
    """The repository's files alone (no ../shared, no $QUICKDRAW_ROOT, no Vulkan): the demo still draws."""
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"], cwd=REPO_ROOT,
                           capture_output=True, text=True, check=True).stdout.split("\0")
    clone = tmp_path / "clone"
    for name in filter(None, files):
        source = REPO_ROOT / name
        if source.is_file():
            (clone / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, clone / name)
    assert not (clone.parent / "shared").exists()
    result = _execute(["robot=sapien", "max_moves=40", "hydra.run.dir=outputs/demo"], cwd=clone,
                      env_changes={"VK_ICD_FILENAMES": NO_VULKAN})
    assert result.returncode == 0, result.stderr[-3000:]
    sample = clone / "torchrl_sketch" / "data" / "sample"
    assert f"Quick, Draw! data root: {sample}" in result.stdout and "sample shipped in the package" in result.stdout
    metrics = json.loads((clone / "outputs" / "demo" / "metrics.json").read_text())
    assert metrics["sketch"].startswith("wine bottle #0") and metrics["similarity_to_commanded"] >= 0.9


def test_packaged_sample_holds_test_split_drawings_of_the_13_categories():
    from torchrl_sketch.data import (
        PAPER_CATEGORIES,
        PAPER_TRAIN_CATEGORIES,
        available_categories,
        load_category,
        split_of,
    )
    from torchrl_sketch.data.root import SAMPLE_ROOT

    assert available_categories(SAMPLE_ROOT) == sorted(PAPER_CATEGORIES)
    for category in PAPER_CATEGORIES:
        drawings = load_category(SAMPLE_ROOT, category)
        assert 12 <= len(drawings) <= 30, category
        if category in PAPER_TRAIN_CATEGORIES:
            assert all(split_of(d.key_id) == "test" for d in drawings), category
    attribution = (SAMPLE_ROOT / "README.md").read_text() + (SAMPLE_ROOT / "LICENSE").read_text()
    assert "CC BY 4.0" in attribution and "Google" in attribution
    assert sum(path.stat().st_size for path in SAMPLE_ROOT.rglob("*")) < 500_000


# ------------------------------------------------------------------------------ the user's sketch
def _line_drawing_png(path: Path) -> None:
    """A house: a square, a roof and a circle window, 4 px black lines on white (a scanned-pen look)."""
    image = np.full((300, 400, 3), 255, np.uint8)
    cv2.rectangle(image, (100, 130), (300, 270), (0, 0, 0), 4)
    cv2.polylines(image, [np.array([[100, 130], [200, 40], [300, 130]], np.int32)], False, (0, 0, 0), 4)
    cv2.circle(image, (200, 200), 30, (0, 0, 0), 4)
    cv2.imwrite(str(path), image)


SVG = """<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 200 200" width="200mm" height="200mm">
  <g transform="translate(10 10)">
    <path d="M 20 150 C 20 60, 160 60, 160 150" fill="none" stroke="black"/>
    <polyline points="20,170 90,120 160,170" fill="none" stroke="black"/>
    <line x1="90" y1="20" x2="90" y2="100" stroke="black"/>
  </g>
</svg>
"""


def test_png_line_drawing_is_traced_into_strokes_on_its_lines(tmp_path):
    from torchrl_sketch.data import rasterize
    from torchrl_sketch.data.images import read_sketch_file

    path = tmp_path / "house.png"
    _line_drawing_png(path)
    drawing = read_sketch_file(path)
    assert drawing.category == "house" and 3 <= len(drawing.strokes) <= 12
    points = np.concatenate(drawing.strokes)
    assert points[:, 0].min() == pytest.approx(100, abs=4) and points[:, 0].max() == pytest.approx(300, abs=4)
    assert points[:, 1].min() == pytest.approx(40, abs=6) and points[:, 1].max() == pytest.approx(270, abs=4)
    # every traced point lies on a drawn line (within the line's half width and a pixel)
    lines = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) < 128
    distance = cv2.distanceTransform((~lines).astype(np.uint8), cv2.DIST_L2, 3)
    assert distance[points[:, 1].round().astype(int), points[:, 0].round().astype(int)].max() <= 2.0
    assert rasterize(drawing, 84).sum() > 150


def test_svg_paths_polylines_and_lines_become_strokes(tmp_path):
    from torchrl_sketch.data.images import read_sketch_file

    path = tmp_path / "arch.svg"
    path.write_text(SVG)
    drawing = read_sketch_file(path)
    assert len(drawing.strokes) == 3
    curve, polyline, line = (stroke / (96 / 25.4) for stroke in drawing.strokes)  # 200 user units span 200 mm at 96 px/in
    assert np.allclose(curve[0], [30, 160]) and np.allclose(curve[-1], [170, 160]) and len(curve) > 20
    assert curve[:, 1].min() < 100  # the Bezier curve's bulge, after the group's transform
    assert np.allclose(polyline, [[30, 180], [100, 130], [170, 180]])
    assert np.allclose(line, [[100, 30], [100, 110]])


def test_an_ndjson_sketch_file_gives_its_entry_at_sketch_index():
    from torchrl_sketch.data import load_category
    from torchrl_sketch.data.images import read_sketch_file
    from torchrl_sketch.data.root import SAMPLE_ROOT

    path = SAMPLE_ROOT / "simplified" / "sun.ndjson"
    drawing = read_sketch_file(path, index=2)
    expected = load_category(SAMPLE_ROOT, "sun", limit=3)[2]
    assert drawing.key_id == expected.key_id and drawing.category == "sun"
    with pytest.raises(ValueError, match=r"sketch.index=99 but the file has 30"):
        read_sketch_file(path, index=99)


@pytest.mark.parametrize("name, content", [("blank.png", None), ("empty.svg", '<svg xmlns="http://www.w3.org/2000/svg"/>')])
def test_a_sketch_file_with_no_strokes_is_an_error_naming_the_file(tmp_path, name, content):
    from torchrl_sketch.data.images import EmptySketchError, read_sketch_file

    path = tmp_path / name
    if content is None:
        cv2.imwrite(str(path), np.full((64, 64), 250, np.uint8))
    else:
        path.write_text(content)
    with pytest.raises(EmptySketchError, match=str(path)):
        read_sketch_file(path)


def test_execute_draws_the_users_png_with_the_agent_and_the_svg_with_the_expert(tmp_path):
    from torchrl_sketch.execute import run

    png, svg = tmp_path / "house.png", tmp_path / "arch.svg"
    _line_drawing_png(png)
    svg.write_text(SVG)
    agent = run(compose_config("execute", ["robot=kinematic", f"sketch.file={png}", "max_moves=60"]), tmp_path / "png")
    assert agent["sketch"].startswith("house.png") and agent["source"] == "agent" and agent["moves"] == 60
    assert agent["similarity_to_commanded"] == pytest.approx(1.0)
    expert = run(compose_config("execute", ["robot=sapien", "robot.sim.render=off", f"sketch.file={svg}", "policy=expert",
                                          "max_moves=300"]),
                 tmp_path / "svg")
    assert expert["source"] == "expert" and expert["commanded_similarity_to_reference"] >= 0.9
    assert expert["similarity_to_commanded"] >= 0.9 and expert["tracking_error_max_mm"] <= 1.5
    assert expert["collisions"] == 0


# ---------------------------------------------------------------------------------- bad settings
def test_execute_config_composes_and_the_robot_classes_take_their_values_from_it():
    from torchrl_sketch.robot.arm import ArmSpec, MarkerMount
    from torchrl_sketch.robot.gridmap import Gridmap, Whiteboard
    from torchrl_sketch.robot.kinematics import IKConfig
    from torchrl_sketch.robot.scene import SimConfig

    compose_config("execute")
    for cls in (Whiteboard, Gridmap, IKConfig, SimConfig, ArmSpec, MarkerMount):  # no defaults that could disagree with conf/
        with pytest.raises(TypeError):
            cls()


def test_bad_robot_overrides_fail_at_composition_naming_key_value_and_what_is_allowed():
    with pytest.raises(ConfigCompositionException) as error:
        compose_config("execute", ["robot.gridmap.cell_size=abc"])
    assert "robot.gridmap.cell_size" in str(error.value.__cause__) and "abc" in str(error.value.__cause__)
    with pytest.raises(ConfigCompositionException) as error:
        compose_config("execute", ["robot.ik.on_unreachable=ignore"])
    assert "raise, warn" in str(error.value.__cause__)
    with pytest.raises(ConfigError) as error:
        compose_config("execute", ["robot.gridmap.cell_size=-0.003", "arm.board.up=[-1,0,0]", "max_moves=0",
                                   "lookahead_candidates=0", "lookahead_moves=-1"])
    message = str(error.value)
    assert "lookahead_candidates=0: expected a number > 0" in message
    assert "lookahead_moves=-1: expected a number > 0" in message
    assert "robot.gridmap.cell_size=-0.003: expected a number > 0" in message
    assert "arm.board.up=[-1.0, 0.0, 0.0] is parallel to arm.board.normal" in message
    assert "max_moves=0: expected a number > 0" in message


def test_execute_command_line_rejects_a_bad_override_before_loading_anything(tmp_path):
    result = _execute(["robot.sim.timestep=-1", f"data.root={tmp_path / 'absent'}", f"hydra.run.dir={tmp_path / 'run'}"])
    assert result.returncode != 0
    assert "robot.sim.timestep=-1.0: expected a number > 0" in result.stderr
    assert "data root" not in result.stderr


def test_one_opencv_build_provides_cv2():
    """sapien requires opencv-python; a second OpenCV wheel (e.g. -headless) would overwrite the same cv2 files."""
    import importlib.metadata

    names = ("opencv-python", "opencv-python-headless", "opencv-contrib-python", "opencv-contrib-python-headless")
    installed = {}
    for name in names:
        try:
            installed[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            pass
    assert "opencv-python" in installed
    assert all(version.startswith(cv2.__version__ + ".") for version in installed.values()), (
        f"OpenCV wheels {installed} disagree with the cv2 that imports ({cv2.__version__}): pip overwrote one with another"
    )
