"""``python -m torchrl_sketch.evaluate``: Table 3, Fig. 5 and waypoint files from a real run.

One small evaluation (2 categories x 2 test sketches, the paper's 150-step episode) runs through the
command line with a randomly initialised agent and classifier written here; the tests read what it
left in its run directory. ``book`` is the agent's training category, ``dog`` one it never saw and
that the classifier does not know.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from matplotlib.image import imread
from tensordict import TensorDict

from torchrl_sketch import canvas
from torchrl_sketch.config import compose_config
from torchrl_sketch.data import build_references, drawing_to_canvas, load_category, split_drawings
from torchrl_sketch.envs import SketchEnv, run_episodes
from torchrl_sketch.evaluate import evaluate
from torchrl_sketch.evaluation import write_learning_curve
from torchrl_sketch.evaluation.report import pretraining_history
from torchrl_sketch.evaluation.table3 import PAPER_TABLE3
from torchrl_sketch.models import load_agent
from torchrl_sketch.models.classifier import SketchClassifier, save_classifier
from torchrl_sketch.models.qnet import QNetwork, make_qvalue_actor
from torchrl_sketch.runs import load_checkpoint, save_checkpoint
from torchrl_sketch.training.expert import build_expert, expert_policy

REPO_ROOT = Path(__file__).resolve().parents[1]
CATEGORIES = ["book", "dog"]
PER_CATEGORY = 2
FILE_DRAWINGS = 200
REQUIRED_COLUMNS = [
    "category", "split", "n", "similarity", "mse_similarity", "blank_mse_similarity", "expert_similarity",
    "pretrained_similarity", "reward", "strokes", "points", "velocity", "category_strokes",
    "category_points", "category_velocity", "paper_mse_similarity", "paper_reward",
]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    """A random-init agent (trained on ``book`` only), its pre-training checkpoint and a classifier."""
    folder = tmp_path_factory.mktemp("inputs")
    torch.manual_seed(0)
    agent = make_qvalue_actor()
    save_checkpoint(folder / "agent.pt", {"actor": agent.state_dict(), "categories": ["book"]})
    save_checkpoint(folder / "pretrained.pt", {"qnet": QNetwork().state_dict(),
                                                "config": {"pretrain": {"hidden_activation": True}}})
    save_classifier(folder / "classifier.pt", SketchClassifier(2), ["book", "cat"])
    return {"checkpoint": folder / "agent.pt", "pretrained": folder / "pretrained.pt",
            "classifier.checkpoint": folder / "classifier.pt"}


@pytest.fixture(scope="module")
def official_root(quickdraw_root, tmp_path_factory) -> Path:
    """A folder in the official download layout (``<category>.ndjson``) with the first real drawings."""
    root = tmp_path_factory.mktemp("official")
    for category in CATEGORIES:
        lines = (quickdraw_root / "simplified" / f"{category}.ndjson").read_text().splitlines(keepends=True)
        (root / f"{category}.ndjson").write_text("".join(lines[:FILE_DRAWINGS]))
    return root


@pytest.fixture(scope="module")
def run_dir(inputs, official_root, tmp_path_factory) -> Path:
    """The run directory of one ``python -m torchrl_sketch.evaluate`` call, started outside the repo."""
    out = tmp_path_factory.mktemp("evaluation")
    command = [
        sys.executable, "-m", "torchrl_sketch.evaluate",
        *(f"{key}={path}" for key, path in inputs.items()),
        f"data.root={official_root}", f"eval.categories=[{','.join(CATEGORIES)}]",
        f"eval.per_category={PER_CATEGORY}", f"hydra.run.dir={out}", "threads=1",
    ]
    result = subprocess.run(command, cwd=out, capture_output=True, text=True, timeout=300, check=False)
    assert result.returncode == 0, result.stderr[-3000:]
    return out


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_table3_has_a_row_per_category_and_the_split_means(run_dir):
    rows = read_csv(run_dir / "table3.csv")
    assert set(REQUIRED_COLUMNS) <= set(rows[0])
    assert [row["category"] for row in rows] == [*CATEGORIES, "train mean", "test mean"]
    assert [row["split"] for row in rows] == ["train", "test", "train", "test"]
    assert [int(row["n"]) for row in rows] == [PER_CATEGORY] * 4
    book = rows[0]
    assert float(book["paper_mse_similarity"]) == PAPER_TABLE3["book"].mse_similarity
    assert float(book["paper_reward"]) == PAPER_TABLE3["book"].reward
    assert [int(row["category_drawings"]) for row in rows] == [FILE_DRAWINGS] * 4  # one category per mean row
    for row in rows:
        assert 0.0 < float(row["blank_mse_similarity"]) < 100.0
        assert float(row["category_strokes"]) > 0 and float(row["velocity"]) > 0
    markdown = (run_dir / "table3.md").read_text().splitlines()
    table = [line for line in markdown if line.startswith("| ")]
    assert table[0].split(" | ")[:3] == ["| category", "split", "n"]
    assert len(table) == 1 + len(rows)


def test_expert_retraces_the_test_sketches(run_dir):
    for row in read_csv(run_dir / "table3.csv"):
        assert float(row["expert_similarity"]) > 90.0, row


def test_reward_is_nan_where_the_classifier_does_not_know_the_category(run_dir):
    rows = {row["category"]: row for row in read_csv(run_dir / "table3.csv")}
    assert math.isfinite(float(rows["book"]["reward"]))
    assert math.isnan(float(rows["dog"]["reward"])) and math.isnan(float(rows["dog"]["theta_reward"]))
    assert math.isfinite(float(rows["dog"]["pixel_reward"]))


def test_metrics_json_holds_the_table_means(run_dir):
    metrics = json.loads((run_dir / "metrics.json").read_text())
    rows = {row["category"]: row for row in read_csv(run_dir / "table3.csv")}
    assert metrics["sketches"] == len(CATEGORIES) * PER_CATEGORY
    assert metrics["classifier_categories"] == ["book"]
    for name in ("similarity", "mse_similarity", "expert_similarity"):
        assert metrics["train_mean"][name] == pytest.approx(float(rows["train mean"][name]))
        assert metrics["categories"]["dog"][name] == pytest.approx(float(rows["dog"][name]))
    assert (run_dir / "run_info.json").is_file()


def test_figures_are_png_images(run_dir):
    for index in range(PER_CATEGORY):
        for category in CATEGORIES:
            image = imread(run_dir / "figures" / f"{category}_{index}.png")
            assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 300
    overview = imread(run_dir / "overview.png")
    assert overview.shape[0] > overview.shape[1] / 2


def test_waypoint_files_replay_to_the_scores_of_the_table(run_dir, official_root):
    """Replaying each waypoint file in a fresh env gives the canvas whose similarity was reported."""
    sketches = {(row["category"], int(row["index"])): row for row in read_csv(run_dir / "sketches.csv")}
    test_fraction = json.loads((run_dir / "run_info.json").read_text())["config"]["data"]["test_fraction"]
    for category in CATEGORIES:
        drawings = split_drawings(load_category(official_root, category), "test", test_fraction)[:PER_CATEGORY]
        for index, drawing in enumerate(drawings):
            record = json.loads((run_dir / "waypoints" / f"{category}_{index}.json").read_text())
            assert record["canvas_size"] == canvas.CANVAS_SIZE and record["key_id"] == drawing.key_id
            waypoints = np.asarray(record["waypoints"])
            assert waypoints.shape == (151, 3) and waypoints[0, 2] == 0
            final = replay(build_references([drawing], [category]), waypoints)
            reference = torch.from_numpy(canvas.rasterize_strokes(drawing_to_canvas(drawing)))
            expected = float(sketches[(category, index)]["similarity"])
            assert float(canvas.similarity(final, reference)) == pytest.approx(expected, abs=1e-6)


def test_expert_waypoints_replay_to_the_recorded_canvas(quickdraw_root):
    drawings = [d for c in CATEGORIES for d in split_drawings(load_category(quickdraw_root, c), "test")[:2]]
    references = build_references(drawings, CATEGORIES)
    expert = build_expert(references, [drawing_to_canvas(d) for d in drawings], 150, min_gain=2)
    env = SketchEnv(references, batch_size=len(drawings), pixel_strokes=150, total_strokes=150, seed=0)
    episodes = run_episodes(env, expert_policy(expert))
    assert bool((episodes.similarity > 0.9).all()), episodes.similarity
    for row in range(len(drawings)):
        single = references[row : row + 1]
        final = replay(single, episodes.waypoints[row].numpy())
        assert torch.equal(final, episodes.canvas[row])


def replay(references: TensorDict, waypoints: np.ndarray) -> torch.Tensor:
    """The final canvas of a fresh one-sketch env driven by the actions of ``waypoints``."""
    actions = canvas.waypoints_to_actions(waypoints)
    env = SketchEnv(references, batch_size=1, pixel_strokes=len(actions), total_strokes=len(actions), seed=0)
    td = env.reset()
    assert td["pen"][0].tolist() == list(waypoints[0, :2])
    for action in actions:
        td = env.step(td.set("action", torch.tensor([int(action)])))["next"]
    return canvas.unpack_canvas(td["canvas"][0])


@pytest.mark.parametrize("moves", [None, 3])
def test_a_planning_agent_is_scored_on_the_drawings_it_makes(inputs, official_root, tmp_path, moves):
    """``eval.lookahead_candidates=2``, at every move or at the first ``eval.lookahead_moves``: the table
    and metrics.json say how the agent planned, and its waypoint files replay to the similarities
    reported (a 40-move episode keeps the rollouts short)."""
    cfg = compose_config("evaluate", [
        f"checkpoint={inputs['checkpoint']}", "pretrained=null", f"classifier.checkpoint={inputs['classifier.checkpoint']}",
        f"data.root={official_root}", "eval.categories=[book]", "eval.per_category=2", "eval.figures=false",
        "eval.lookahead_candidates=2", f"eval.lookahead_moves={'null' if moves is None else moves}",
        "dqn.total_strokes=40", "dqn.pixel_strokes=30", "threads=1"])
    metrics = evaluate(cfg, tmp_path)
    assert metrics["lookahead_candidates"] == 2 and metrics["lookahead_moves"] == moves
    which = "each move" if moves is None else f"each of the first {moves} moves"
    assert f"{which} the best of 2 by rollouts" in (tmp_path / "table3.md").read_text().splitlines()[0]
    test_fraction = float(cfg.data.test_fraction)
    drawings = split_drawings(load_category(official_root, "book"), "test", test_fraction)[:2]
    for index, row in enumerate(read_csv(tmp_path / "sketches.csv")):
        waypoints = np.asarray(json.loads((tmp_path / "waypoints" / f"book_{index}.json").read_text())["waypoints"])
        assert waypoints.shape == (41, 3)
        final = replay(build_references([drawings[index]], ["book"]), waypoints)
        reference = torch.from_numpy(canvas.rasterize_strokes(drawing_to_canvas(drawings[index])))
        assert float(canvas.similarity(final, reference)) == pytest.approx(float(row["similarity"]), abs=1e-6)


def test_load_agent_reads_agent_and_pretraining_checkpoints(inputs):
    for key in ("checkpoint", "pretrained"):
        actor = load_agent(inputs[key])
        out = actor(TensorDict({"canvas": torch.zeros(3, 882, dtype=torch.uint8),
                                "reference": torch.zeros(3, 882, dtype=torch.uint8),
                                "pen": torch.full((3, 2), 40), "pen_down": torch.zeros(3, 1, dtype=torch.bool),
                                "step_count": torch.zeros(3, 1, dtype=torch.int64)},
                               batch_size=[3]))
        assert out["action"].shape == (3,) and out["action_value"].shape == (3, canvas.NUM_ACTIONS)
    with pytest.raises(ValueError, match="not an agent checkpoint"):
        load_agent(inputs["classifier.checkpoint"])


def test_missing_input_file_names_it_and_how_to_make_it(inputs, tmp_path):
    missing_agent = compose_config("evaluate", [f"checkpoint={tmp_path / 'none.pt'}"])
    missing_classifier = compose_config("evaluate", [f"checkpoint={inputs['checkpoint']}", "pretrained=null",
                                                     "classifier.checkpoint=checkpoints/absent.pt"])
    with pytest.raises(FileNotFoundError, match=r"none\.pt.*torchrl_sketch\.train"):
        evaluate(missing_agent, tmp_path)
    with pytest.raises(FileNotFoundError, match=r"absent\.pt.*torchrl_sketch\.train_classifier"):
        evaluate(missing_classifier, tmp_path)


def test_evaluate_refuses_a_test_fraction_the_agent_was_not_trained_with(tmp_path):
    """Raising data.test_fraction at evaluation would pull the agent's training drawings into the test set."""
    trained_with = load_checkpoint(REPO_ROOT / "checkpoints" / "agent_dqn.pt")["config"]["data"]["test_fraction"]
    cfg = compose_config("evaluate", [f"data.test_fraction={2 * trained_with}", "pretrained=null"])
    with pytest.raises(ValueError, match=rf"data.test_fraction={2 * trained_with} differs from the {trained_with}.*"
                                         rf"pass data.test_fraction={trained_with}"):
        evaluate(cfg, tmp_path)
    assert not (tmp_path / "table3.csv").exists()


def test_pretraining_history_follows_the_init_chain(tmp_path):
    """A refinement keeps its own evaluations only; the learning curve chains the runs it started from."""
    def run(name: str, epochs: int, init: Path | None, similarities: list[float]) -> Path:
        path = tmp_path / name / "pretrain.pt"
        step = epochs // len(similarities)
        save_checkpoint(path, {"epoch": epochs, "config": {"pretrain": {"init": None if init is None else str(init)}},
                               "history": [{"epoch": step * (i + 1), "eval/similarity": s, "eval/mse_similarity": s}
                                           for i, s in enumerate(similarities)]})
        return path

    first = run("first", 100, None, [0.5, 0.7])
    refined = run("refine_2", 20, run("refine_1", 40, first, [0.8]), [0.85, 0.9])
    history = pretraining_history(refined)
    assert [(row["run"], row["epoch"], row["eval/similarity"]) for row in history] == [
        (0, 50, 0.5), (0, 100, 0.7), (1, 140, 0.8), (2, 150, 0.85), (2, 160, 0.9)]
    assert write_learning_curve(tmp_path / "curve.png", refined, None).stat().st_size > 10_000
    in_place = run("in_place", 10, tmp_path / "in_place" / "pretrain.pt", [0.6])  # fine-tuned over itself
    assert [row["epoch"] for row in pretraining_history(in_place)] == [10]
    agent = tmp_path / "dqn" / "dqn_last.pt"  # DAgger after Double-DQN: the agent's history counts strokes
    save_checkpoint(agent, {"frames": 1000, "config": {"pretrain": {"init": str(first)}},
                            "history": [{"strokes": 1000, "eval/similarity": 0.75}]})
    after_dqn = run("after_dqn", 30, agent, [0.8])
    assert [(row["run"], row["epoch"]) for row in pretraining_history(after_dqn)] == [(0, 30)]
