"""Random-stroke references and supervised pre-training of the Q-network."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from torchrl_sketch.canvas import NUM_ACTIONS, decode_action
from torchrl_sketch.config import compose_config
from torchrl_sketch.envs import SketchEnv
from torchrl_sketch.models import load_agent, make_qvalue_actor
from torchrl_sketch.training.pretrain import FINAL_CHECKPOINT, LAST_CHECKPOINT, run_pretraining, stroke_style
from torchrl_sketch.training.random_strokes import StrokeStyle, draw_random_references, supervised_samples

torch.set_num_threads(1)
CONF_DIR = Path(__file__).resolve().parents[1] / "conf"
STYLE = stroke_style(compose_config("pretrain"))


@pytest.fixture(scope="module")
def references():
    return draw_random_references(12, torch.Generator().manual_seed(3), 60, STYLE)


def test_replaying_the_actions_reproduces_every_canvas_exactly(references):
    for i in range(len(references)):
        item = references[i : i + 1]
        env = SketchEnv(item.select("reference", "start", "category"), batch_size=1, pixel_strokes=60, total_strokes=60)
        td = env.reset()
        for k in range(int(item["num_strokes"])):
            assert torch.equal(td["canvas"], item["trajectory", "canvas"][:, k])
            assert torch.equal(td["pen"], item["trajectory", "pen"][:, k])
            td["action"] = item["actions"][:, k]
            td = env.step(td)["next"]
            assert torch.equal(td["pen"] - item["trajectory", "pen"][:, k], torch.stack(decode_action(item["actions"][:, k])[:2], -1))
        assert torch.equal(td["canvas"], item["reference"])
        assert float(td["similarity"]) == 1.0


def test_references_have_ink_pen_up_jumps_and_1_to_max_strokes_moves(references):
    assert ((references["num_strokes"] >= 1) & (references["num_strokes"] <= 60)).all()
    samples = supervised_samples(references)
    assert len(samples) == int(references["num_strokes"].sum())
    assert ((samples["action"] >= 0) & (samples["action"] < NUM_ACTIONS)).all()
    assert references["reference"].any(-1).all()
    pen_down = decode_action(samples["action"])[2]
    assert 0 < int((pen_down == 0).sum()) < len(samples) // 2


def test_same_seed_same_references_other_seed_other_references(references):
    again = draw_random_references(12, torch.Generator().manual_seed(3), 60, STYLE)
    other = draw_random_references(12, torch.Generator().manual_seed(4), 60, STYLE)
    assert torch.equal(again["reference"], references["reference"])
    assert torch.equal(again["actions"], references["actions"])
    assert not torch.equal(other["reference"], references["reference"])


def test_bad_style_is_rejected():
    with pytest.raises(ValueError, match="turn_probability"):
        StrokeStyle(lift_probability=0.05, turn_probability=1.5, long_move_bias=2.0)


def _config(tmp_path: Path, *overrides: str):
    return compose_config("pretrain", [
        "pretrain.batch_size=16",
        "pretrain.lr=1e-3",
        "pretrain.references_per_refresh=16",
        "pretrain.refresh_every=25",
        "pretrain.log_interval=25",
        "pretrain.eval.heldout_references=16",
        "pretrain.eval.sketches_per_category=1",
        "pretrain.progress=false",
        "pretrain.total_strokes=20",
        "threads=1",
        *overrides,
    ])


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_short_pretraining_lowers_the_loss_and_beats_chance(tmp_path):
    cfg = _config(tmp_path, "pretrain.epochs=250", "pretrain.eval.interval=250", "pretrain.checkpoint_interval=100")
    path = run_pretraining(cfg, tmp_path)
    assert path == tmp_path / FINAL_CHECKPOINT and path.is_file()
    assert (tmp_path / LAST_CHECKPOINT).is_file()
    losses = [float(line.split(",")[1]) for line in (tmp_path / "logs/pretrain/scalars/train/loss.csv").read_text().splitlines()]
    assert len(losses) == 10 and losses[-1] < losses[0]
    metrics = torch.load(path, weights_only=False)["metrics"]
    assert metrics["eval/heldout_accuracy"] > 5 / NUM_ACTIONS
    assert 0.0 <= metrics["eval/mse_similarity"] <= 1.0
    assert metrics["eval/similarity"] <= 1.0
    actor = load_agent(path)
    assert sum(p.numel() for p in actor.parameters()) == 1_889_426
    qnet = make_qvalue_actor()
    qnet.load_state_dict(torch.load(path, weights_only=True)["actor"])
    assert all(torch.equal(a, b) for a, b in zip(actor.parameters(), qnet.parameters()))


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_resumed_run_ends_with_the_weights_of_an_uninterrupted_run(tmp_path):
    common = (
        "pretrain.epochs=12",
        "pretrain.refresh_every=5",
        "pretrain.eval.interval=100",
        "pretrain.batch_size=8",
        "pretrain.total_strokes=2",
        "pretrain.eval.heldout_references=2",
    )
    straight = run_pretraining(_config(tmp_path, *common), tmp_path / "straight")
    interrupted = tmp_path / "interrupted"
    run_pretraining(_config(tmp_path, *common, "pretrain.epochs=7", "pretrain.checkpoint_interval=4"), interrupted)
    (interrupted / FINAL_CHECKPOINT).unlink()
    resumed = run_pretraining(_config(tmp_path, *common, "pretrain.checkpoint_interval=4", "resume=true"), interrupted)
    a = torch.load(straight, weights_only=False)["qnet"]
    b = torch.load(resumed, weights_only=False)["qnet"]
    assert all(torch.equal(a[key], b[key]) for key in a)


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_fine_tuning_starts_from_the_init_checkpoints_network(tmp_path):
    """``pretrain.init``: the checkpoint's architecture and weights, not a fresh network of ``model``."""
    common = ("pretrain.epochs=5", "pretrain.refresh_every=5", "pretrain.eval.interval=100", "pretrain.batch_size=8",
              "pretrain.total_strokes=2", "pretrain.eval.heldout_references=2")
    start = run_pretraining(_config(tmp_path, *common, "model.time_features=true"), tmp_path / "start")
    # A learning rate so small that every weight stays within 1e-9 of where it started.
    tuned = run_pretraining(_config(tmp_path, *common, f"pretrain.init={start}", "pretrain.lr=1e-12"), tmp_path / "tuned")
    before, after = torch.load(start, weights_only=False), torch.load(tuned, weights_only=False)
    assert after["network"] == before["network"] and after["network"]["time_features"], "the checkpoint's options"
    assert all(torch.allclose(before["qnet"][key], after["qnet"][key], rtol=0, atol=1e-9) for key in before["qnet"])
    with pytest.raises(FileNotFoundError, match="pretrain.init=missing.pt"):
        run_pretraining(_config(tmp_path, *common, "pretrain.init=missing.pt"), tmp_path / "missing")
