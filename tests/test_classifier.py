"""The sketch classifier and Theta, trained and scored on real Quick, Draw! sketches."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_sketch import canvas
from torchrl_sketch.config import ConfigError, compose_config
from torchrl_sketch.data import (
    PAPER_CATEGORIES,
    available_categories,
    build_references,
    load_category,
    rasterize,
    split_drawings,
)
from torchrl_sketch.envs import SketchEnv
from torchrl_sketch.models.classifier import (
    ClassifierReward,
    SketchClassifier,
    canvas_input,
    check_classifier_knows,
    load_classifier,
    load_classifier_reward,
    save_classifier,
)
from torchrl_sketch.training.classifier import (
    Augmentation,
    PrefixCanvases,
    evaluate_checkpoint,
    ink_order,
    run_classifier_training,
)

REPO_ROOT = Path(__file__).resolve().parents[1]
SHIPPED = REPO_ROOT / "checkpoints" / "classifier_paper13.pt"
SHIPPED_ALL = REPO_ROOT / "checkpoints" / "classifier_all.pt"
NO_AUGMENTATION = Augmentation(truncate_prob=0.0, stroke_prefix_prob=0.0, max_shift=0, empty_prob=0.0, stroke_dropout=0.0,
                               stroke_jitter=0, max_scale=0.0, max_rotation_deg=0.0)
SMALL_CATEGORIES = ["book", "hammer", "sun", "wine bottle"]


def classifier_config(*overrides: str):
    """The real ``train_classifier`` config, shrunk by overrides."""
    return compose_config("train_classifier", overrides)


def packed(images: np.ndarray) -> torch.Tensor:
    return canvas.pack_canvas(torch.from_numpy(images))


@pytest.fixture(scope="module")
def trained(quickdraw_root, tmp_path_factory):  # the default data root must hold the development data
    """A short real training run on 4 categories (~160 train sketches each)."""
    run_dir = tmp_path_factory.mktemp("classifier_run")
    cfg = classifier_config(
        f"classifier.categories=[{','.join(SMALL_CATEGORIES)}]",
        "classifier.max_per_category=200",
        "classifier.train.steps=120",
        "classifier.train.batch_size=64",
        "classifier.train.log_interval=20",
        "threads=1",
    )
    checkpoint = run_classifier_training(cfg, run_dir)
    return run_dir, checkpoint


@pytest.fixture(scope="module")
def test_sketches():
    """Finished test-split sketches of the small categories, as packed canvases and labels."""
    images, labels = [], []
    for label, category in enumerate(SMALL_CATEGORIES):
        drawings = split_drawings(load_category(None, category, limit=200), "test", test_fraction=0.2)[:12]
        images += [rasterize(drawing) for drawing in drawings]
        labels += [label] * len(drawings)
    return packed(np.stack(images)), torch.tensor(labels)


def test_short_training_clearly_beats_chance_and_writes_its_outputs(trained):
    run_dir, checkpoint = trained
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["categories"] == SMALL_CATEGORIES
    assert metrics["test"]["chance"] == pytest.approx(0.25)
    assert metrics["test"]["accuracy"] > 0.6
    assert metrics["test"]["mean_theta"] > 0.45
    assert set(metrics["test"]["per_category"]) == set(SMALL_CATEGORIES)
    assert sum(sum(row) for row in metrics["test"]["confusion_matrix"]) == metrics["test"]["test_sketches"]
    # The validation split is the agent's (data.val_fraction), held out of training like the test split.
    drawings = [d for c in SMALL_CATEGORIES for d in load_category(None, c, limit=200)]
    expected = {split: len(split_drawings(drawings, split, test_fraction=0.2, val_fraction=0.05))
                for split in ("train", "validation", "test")}
    assert metrics["train_sketches"] == expected["train"]
    assert metrics["validation"]["test_sketches"] == expected["validation"] > 0
    assert metrics["test"]["test_sketches"] == expected["test"]
    assert metrics["validation"]["accuracy"] > 0.6
    rows = (run_dir / "metrics.csv").read_text().splitlines()
    assert rows[0].split(",")[:3] == ["category", "test_sketches", "accuracy"] and len(rows) == 1 + 4
    assert (run_dir / "confusion_matrix.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert checkpoint == run_dir / "classifier.pt"
    summary = json.loads(checkpoint.with_suffix(".json").read_text())
    assert summary["config"]["classifier"]["train"]["steps"] == 120
    assert summary["metrics"]["test"]["accuracy"] == metrics["test"]["accuracy"]
    _, stored = load_classifier(checkpoint)
    assert stored["categories"] == SMALL_CATEGORIES
    assert stored["metrics"]["test"]["accuracy"] == metrics["test"]["accuracy"]
    assert stored["config"]["seed"] == 0


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_same_seed_trains_the_same_weights(tmp_path):
    overrides = ("classifier.categories=[book,sun]", "classifier.max_per_category=30", "classifier.train.steps=4")
    overrides += ("threads=1",)
    weights = []
    for name in ("first", "second"):
        checkpoint = run_classifier_training(classifier_config(*overrides), tmp_path / name)
        weights.append(load_classifier(checkpoint)[0].state_dict())
    assert all(torch.equal(weights[0][key], weights[1][key]) for key in weights[0])


def test_save_load_round_trip_gives_identical_outputs(trained, test_sketches, tmp_path):
    model, stored = load_classifier(trained[1])
    copy_path = save_classifier(tmp_path / "copy.pt", model, stored["categories"], stored["config"], stored["metrics"])
    copy, _ = load_classifier(copy_path)
    canvases, _ = test_sketches
    with torch.inference_mode():
        assert torch.equal(model(canvas_input(canvases)), copy(canvas_input(canvases)))
    assert not list(tmp_path.glob(".*.tmp"))


def test_theta_is_the_true_category_probability(trained, test_sketches):
    theta = load_classifier_reward(trained[1])
    canvases, labels = test_sketches
    values = theta(canvases, labels)
    assert values.shape == labels.shape and values.dtype == torch.float32 and values.device == canvases.device
    assert bool(((values >= 0) & (values <= 1)).all())
    with torch.inference_mode():
        probabilities = theta.model(canvas_input(canvases)).softmax(-1)
    torch.testing.assert_close(values, probabilities[torch.arange(len(labels)), labels])
    assert float(values.mean()) > 0.45


def test_env_categories_are_mapped_onto_the_classifier_outputs(trained, test_sketches):
    canvases, labels = test_sketches
    own = load_classifier_reward(trained[1])
    env_categories = ["wine bottle", "book"]
    remapped = load_classifier_reward(trained[1], env_categories=env_categories)
    keep = (labels == 0) | (labels == 3)
    env_labels = torch.where(labels[keep] == 3, 0, 1)
    torch.testing.assert_close(remapped(canvases[keep], env_labels), own(canvases[keep], labels[keep]))
    with pytest.raises(ValueError, match="does not know the categories \\['dog'\\]"):
        load_classifier_reward(trained[1], env_categories=["book", "dog"])


def test_theta_rewards_every_environment_of_a_batch_in_the_last_phase(trained):
    drawings = [drawing for name in SMALL_CATEGORIES for drawing in load_category(None, name, limit=5)]
    references = build_references(drawings, SMALL_CATEGORIES)
    theta = load_classifier_reward(trained[1])
    env = SketchEnv(references, batch_size=6, pixel_strokes=2, total_strokes=5, theta=theta, seed=3)
    rollout = env.rollout(5, break_when_any_done=False)
    reward = rollout["next", "reward"]
    assert reward.shape == (6, 5, 1) and reward.dtype == torch.float32
    classifier_phase = reward[:, 2:]
    assert bool(((classifier_phase >= 0) & (classifier_phase <= 1)).all())
    final = rollout["next"][:, -1]
    torch.testing.assert_close(reward[:, -1, 0], theta(final["canvas"], final["category"].squeeze(-1)))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_theta_follows_the_canvas_device(trained, test_sketches):
    theta = load_classifier_reward(trained[1])
    canvases, labels = test_sketches
    on_cpu = theta(canvases, labels)
    on_gpu = theta(canvases.cuda(), labels.cuda())
    assert on_gpu.device.type == "cuda" and theta.device.type == "cuda"
    torch.testing.assert_close(on_gpu.cpu(), on_cpu, atol=1e-4, rtol=1e-4)


def test_theta_rejects_malformed_input(trained, test_sketches):
    theta = load_classifier_reward(trained[1])
    canvases, labels = test_sketches
    with pytest.raises(ValueError, match=r"uint8 \[B, 882\]"):
        theta(canvases.float(), labels)
    with pytest.raises(ValueError, match=r"uint8 \[B, 882\]"):
        theta(canvases[:, :100], labels)
    with pytest.raises(ValueError, match="shape"):
        theta(canvases, labels[:-1])
    with pytest.raises(ValueError, match=r"\[0, 4\)"):
        theta(canvases, labels + 4)
    with pytest.raises(ValueError, match="not a classifier checkpoint"):
        bad = trained[0] / "not_a_classifier.pt"
        torch.save({"weights": 1}, bad)
        load_classifier(bad)
    with pytest.raises(ValueError, match="'paper', 'all' or a list"):
        run_classifier_training(classifier_config("classifier.categories=everything"), trained[0] / "bad")
    with pytest.raises(ValueError, match="must be >= data.test_fraction"):
        run_classifier_training(classifier_config("classifier.test_fraction=0.01"), trained[0] / "bad")


def test_training_prefixes_are_the_canvases_the_expert_sees_in_the_environment():
    drawings = load_category(None, "bus", limit=2)
    references = build_references(drawings, ["bus"])
    prefixes = PrefixCanvases([canvas.fit_to_canvas(d.strokes) for d in drawings])
    for index, drawing in enumerate(drawings):
        pixels, _, _, num_moves = ink_order(canvas.fit_to_canvas(drawing.strokes))
        assert np.array_equal(np.sort(np.flatnonzero(rasterize(drawing))), pixels)
        actions = canvas.waypoints_to_actions(canvas.trace_waypoints(canvas.fit_to_canvas(drawing.strokes)))
        env = SketchEnv(references, batch_size=1, pixel_strokes=len(actions), total_strokes=len(actions), seed=0)
        td = env.reset(TensorDict({"reference_index": torch.tensor([index])}, batch_size=[1]))
        for step, action in enumerate(actions, start=1):
            td = env.step(td.set("action", torch.tensor([int(action)])))["next"]
            if step in (1, num_moves // 3, num_moves // 2, num_moves):
                expected = prefixes.prefix([index], step / num_moves)
                assert torch.equal(td["canvas"], packed(expected)), f"after {step} of {num_moves} moves"


def test_an_empty_canvas_favours_no_category():
    if not SHIPPED.is_file():
        pytest.skip(f"no shipped classifier at {SHIPPED}")
    theta = load_classifier_reward(SHIPPED)
    every_category = torch.arange(len(theta.categories))
    probabilities = theta(torch.zeros(len(every_category), canvas.packed_size(), dtype=torch.uint8), every_category)
    assert float(probabilities.max()) < 3.0 / len(theta.categories)


def test_shipped_checkpoint_recognises_full_test_sketches_of_its_categories():
    if not SHIPPED.is_file():
        pytest.skip(f"no shipped classifier at {SHIPPED}")
    model, stored = load_classifier(SHIPPED)
    assert isinstance(model, SketchClassifier) and stored["categories"] == list(PAPER_CATEGORIES)
    theta = ClassifierReward(model, stored["categories"])
    images, labels = [], []
    for label, category in enumerate(stored["categories"]):
        drawings = split_drawings(load_category(None, category, limit=120), "test", test_fraction=0.2)
        images += [rasterize(drawing) for drawing in drawings]
        labels += [label] * len(drawings)
    canvases, labels = packed(np.stack(images)), torch.tensor(labels)
    with torch.inference_mode():
        accuracy = float((model(canvas_input(canvases)).argmax(-1) == labels).float().mean())
    chance = 1.0 / len(stored["categories"])
    assert accuracy > 0.7 > 5 * chance
    assert float(theta(canvases, labels).mean()) > 0.5
    assert SHIPPED.stat().st_size < 5 * 2**20


# ------------------------------------------------------------------------------ every category
@pytest.mark.usefixtures("quickdraw_root")  # bicycle is not among the package's sample categories
def test_augmented_canvases_leave_out_whole_strokes_and_move_the_rest():
    drawings = load_category(None, "bicycle", limit=6)
    strokes = [canvas.fit_to_canvas(d.strokes) for d in drawings]
    prefixes = PrefixCanvases(strokes)
    rng = np.random.default_rng(0)
    indices = list(range(len(drawings)))
    assert np.array_equal(prefixes.sample(indices, NO_AUGMENTATION, rng)[0], prefixes.full(indices))
    dropout = dataclasses.replace(NO_AUGMENTATION, stroke_dropout=0.5)
    left_out = 0
    for _ in range(5):
        for index, sampled in zip(indices, prefixes.sample(indices, dropout, rng)[0]):
            pixels, owner = prefixes.orders[index][0], prefixes.stroke_of_pixel[index]
            inked = sampled.reshape(-1)[pixels].astype(bool)
            assert sampled.sum() == inked.sum() > 0  # nothing but the drawing's own pixels
            for stroke in np.unique(owner):  # each stroke's pixels (those it inks first) all kept or all left out
                assert inked[owner == stroke].all() or not inked[owner == stroke].any()
                left_out += not inked[owner == stroke].any()
    assert left_out > 10
    affine = dataclasses.replace(NO_AUGMENTATION, max_scale=0.15, max_rotation_deg=10.0)
    moved = prefixes.sample(indices, affine, rng)[0]
    full = prefixes.full(indices)
    overlap = (moved & full).sum((1, 2)) / full.sum((1, 2))
    assert overlap.mean() < 0.8 and overlap.min() > 0.1, overlap  # moved, still on the same drawing


def test_unknown_category_names_fail_at_composition_listing_the_available_ones():
    available = available_categories(None)
    for key in ("classifier.categories", "data.train_categories"):
        with pytest.raises(ConfigError) as error:
            compose_config("train_classifier", [f"{key}=[book,flying carpet]"])
        message = str(error.value)
        assert f"{key}: unknown categories ['flying carpet']" in message
        assert f"has {len(available)}: {', '.join(available)}" in message


def test_all_train_categories_are_every_file_but_the_test_categories():
    cfg = compose_config("train", ["data.train_categories=all", "stages.classifier=checkpoints/classifier_all.pt"])
    test = set(cfg.data.test_categories)
    assert list(cfg.data.train_categories) == [name for name in available_categories(None) if name not in test]
    with pytest.raises(ConfigError, match=r"lacks the data.train_categories \['cat'\]"):
        compose_config("train", ["data.train_categories=[book,cat]", "stages.classifier=null"])


@pytest.fixture(scope="module")
def shipped_all():
    if not SHIPPED_ALL.is_file():
        pytest.skip(f"no shipped all-category classifier at {SHIPPED_ALL}")
    return SHIPPED_ALL


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_all_category_classifier_beats_trivial_baselines_on_its_held_out_sketches(shipped_all):
    known = load_classifier(shipped_all)[1]["categories"]
    assert known == available_categories(None) and len(known) == 345
    sliced = known[::35]  # 10 categories spread over the alphabet, ~40 held-out sketches each
    figures = evaluate_checkpoint(shipped_all, categories=sliced)
    assert set(figures["per_category"]) == set(sliced) and figures["test_sketches"] > 300
    assert figures["chance"] == pytest.approx(1 / 345)
    assert figures["accuracy"] > 0.4 > 3 * figures["majority_baseline"]  # over all 345 outputs
    assert figures["top3_accuracy"] > figures["accuracy"] + 0.05
    assert figures["mean_theta"] > 100 * figures["chance"]


def test_all_category_checkpoint_is_small_and_records_how_it_was_made(shipped_all):
    record = json.loads(shipped_all.with_suffix(".json").read_text())
    assert record["command"][0].endswith("train_classifier.py") and "classifier=all" in record["command"]
    assert len(record["git"]["commit"]) == 40
    assert record["config"]["classifier"]["categories"] == "all" and record["config"]["threads"] == 1
    assert record["metrics"]["parameters"] == sum(p.numel() for p in load_classifier(shipped_all)[0].parameters())
    assert len(record["metrics"]["test"]["most_confused"]) == 20
    assert shipped_all.stat().st_size < 4 * 2**20


def test_theta_needs_a_classifier_that_knows_the_train_categories(shipped_all):
    check_classifier_knows(shipped_all, ["cat", "house", "tree"])
    with pytest.raises(ValueError, match=r"does not know the train categories \['cat'\].*classifier_all.pt"):
        check_classifier_knows(SHIPPED, ["book", "cat"])
