"""The training pipeline: configs compose, the Double-DQN target, the smoke experiment, resume after a kill."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import DQNLoss

from torchrl_sketch import canvas
from torchrl_sketch.config import TrainedLayers, compose_config
from torchrl_sketch.envs import SketchEnv
from torchrl_sketch.models import make_qvalue_actor
from torchrl_sketch.models.qnet import QNetwork
from torchrl_sketch.runs import REPO_ROOT, load_checkpoint
from torchrl_sketch.train import resolve_checkpoint
from torchrl_sketch.training.dqn import freeze_untrained_layers, run_dqn

EXPERIMENTS = sorted(p.stem for p in (REPO_ROOT / "conf" / "experiment").glob("*.yaml"))


def compose_train(*overrides: str):
    return compose_config("train", overrides)


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_composes(experiment):
    cfg = compose_train(f"+experiment={experiment}")
    assert cfg.dqn.total_strokes >= cfg.dqn.pixel_strokes
    assert cfg.stages.dqn


def test_paper_experiment_holds_table_2():
    cfg = compose_train("+experiment=paper")
    assert cfg.data.canvas_size == 84 and canvas.PATCH_SIZE == 11 and canvas.NUM_ACTIONS == 242
    assert (cfg.dqn.gamma, cfg.dqn.buffer_size, cfg.dqn.batch_size) == (0.9, 10_000, 128)
    assert (cfg.pretrain.epochs, cfg.pretrain.max_strokes, cfg.pretrain.lr, cfg.pretrain.batch_size) == (60_000, 100, 1e-5, 128)
    assert cfg.pretrain.total_strokes == 100
    assert (cfg.dqn.target_update, cfg.dqn.epsilon, cfg.dqn.pixel_strokes, cfg.dqn.total_strokes) == (10_000, 0.1, 100, 150)
    assert (cfg.dqn.max_total_strokes, cfg.optim.lr, cfg.dqn.loss_function, cfg.data.train_size) == (150_000, 1e-6, "l2", 2800)
    assert (cfg.env.similarity_scale, cfg.env.step_penalty) == (1000.0, 0.02)


def test_double_dqn_target_matches_a_hand_computation():
    """DQNLoss(double_dqn=True): y = r + gamma (1 - done) Q_target(s', argmax_a Q_online(s', a))."""
    torch.manual_seed(0)
    blank = canvas.pack_canvas(torch.zeros(1, 84, 84, dtype=torch.bool))
    references = TensorDict(reference=blank, start=torch.tensor([[40, 40]]), category=torch.zeros(1, dtype=torch.int64),
                            batch_size=[1])
    env = SketchEnv(references, batch_size=4, pixel_strokes=5, total_strokes=5, seed=0)
    actor = make_qvalue_actor()
    loss_module = DQNLoss(actor, loss_function="l2", delay_value=True, double_dqn=True, action_space=env.action_spec)
    gamma = 0.9
    loss_module.make_value_estimator(gamma=gamma)
    with torch.no_grad():  # make the target network differ from the online one
        loss_module.target_value_network_params.apply(lambda p: p.add_(0.05 * torch.randn_like(p)))

    td = env.reset()
    td["action"] = torch.tensor([3, 130, 200, 60])
    td = env.step(td)
    td["next", "reward"] = torch.tensor([[1.0], [-0.5], [0.25], [2.0]])
    td["next", "terminated"] = td["next", "done"] = torch.tensor([[False], [True], [False], [False]])

    with torch.no_grad():
        q_online_next = actor(td["next"].clone())["action_value"]
        with loss_module.target_value_network_params.to_module(actor):
            q_target_next = actor(td["next"].clone())["action_value"]
        q = actor(td.clone())["action_value"].gather(-1, td["action"][:, None]).squeeze(-1)
    chosen = q_online_next.argmax(-1, keepdim=True)
    target = td["next", "reward"].squeeze(-1) + gamma * (~td["next", "terminated"].squeeze(-1)) * q_target_next.gather(-1, chosen).squeeze(-1)
    expected = (q - target).square().mean()
    vanilla_target = td["next", "reward"].squeeze(-1) + gamma * (~td["next", "terminated"].squeeze(-1)) * q_target_next.max(-1).values
    assert (q - vanilla_target).square().mean().item() != pytest.approx(expected.item(), rel=1e-3)
    assert loss_module(td)["loss"].item() == pytest.approx(expected.item(), rel=1e-4)


def run_train(run_dir: Path, *overrides: str, **popen) -> subprocess.Popen:
    command = [sys.executable, "-m", "torchrl_sketch.train", "+experiment=smoke", f"hydra.run.dir={run_dir}", *overrides]
    return subprocess.Popen(command, cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"}, **popen)


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_smoke_experiment_trains_checkpoints_and_evaluates(tmp_path):
    process = run_train(tmp_path)
    output, _ = process.communicate(timeout=600)
    assert process.returncode == 0, output
    info = json.loads((tmp_path / "run_info.json").read_text())
    assert info["seed"] == 0 and info["versions"]["torchrl"] and "commit" in info["git"]
    assert info["config"]["dqn"]["max_total_strokes"] == 256
    assert info["machine"]["cores"] >= 1
    assert set(info["stage_seconds"]) == {"pretrain", "dqn", "evaluate"}  # the shipped classifier: no stage
    assert all(seconds > 0 for seconds in info["stage_seconds"].values())
    state = load_checkpoint(tmp_path / "checkpoints" / "dqn_last.pt")
    assert state["frames"] == 256 and state["updates"] == 256 // 32 * 4
    assert (tmp_path / "checkpoints" / "pretrain.pt").is_file()
    with open(tmp_path / "eval" / "table3.csv") as f:
        rows = list(csv.DictReader(f))
    assert [row["category"] for row in rows] == ["book", "whale", "dog", "train mean", "test mean"]
    assert all(0.0 <= float(row["mse_similarity"]) <= 100.0 for row in rows)
    assert list((tmp_path / "eval" / "waypoints").glob("*.json"))
    losses = (tmp_path / "logs" / "dqn" / "scalars" / "train" / "loss.csv").read_text().split()
    assert len(losses) == 256 // 32


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_smoke_experiment_on_categories_beyond_the_paper_with_the_all_category_theta(tmp_path):
    """Any Quick, Draw! categories train and evaluate with checkpoints/classifier_all.pt as Theta."""
    process = run_train(tmp_path, "data.train_categories=[cat,house,tree]", "stages.classifier=checkpoints/classifier_all.pt",
                        "eval.categories=[cat,house,apple]")
    output, _ = process.communicate(timeout=600)
    assert process.returncode == 0, output
    assert load_checkpoint(tmp_path / "checkpoints" / "dqn_last.pt")["categories"] == ["cat", "house", "tree"]
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert metrics["classifier_categories"] == ["cat", "house", "apple"]  # Theta scores the unseen apple too
    assert all(metrics["categories"][name]["theta_reward"] > 0.0 for name in ("cat", "house", "apple"))  # not NaN
    with open(tmp_path / "eval" / "table3.csv") as f:
        assert [(row["category"], row["split"]) for row in csv.DictReader(f)][:3] == [
            ("cat", "train"), ("house", "train"), ("apple", "test")]
    losses = (tmp_path / "logs" / "dqn" / "scalars" / "train" / "loss.csv").read_text().split()
    assert len(losses) == 256 // 32


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_a_theta_that_lacks_a_train_category_fails_before_pre_training(tmp_path):
    process = run_train(tmp_path, "data.train_categories=[cat,house]")  # stages.classifier: the paper's 13
    output, _ = process.communicate(timeout=600)
    assert process.returncode != 0 and "does not know the train categories ['cat', 'house']" in output
    assert not (tmp_path / "checkpoints" / "pretrain.pt").exists()


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_killed_run_resumes_from_its_last_checkpoint_with_the_same_step_count(tmp_path):
    overrides = ("dqn.max_total_strokes=2048", "dqn.checkpoint_interval=8", "stages.evaluate=false")
    process = run_train(tmp_path, *overrides, start_new_session=True)
    checkpoint = tmp_path / "checkpoints" / "dqn_last.pt"
    deadline = time.monotonic() + 300
    while not checkpoint.is_file() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert checkpoint.is_file(), process.communicate()[0]
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    killed_at = load_checkpoint(checkpoint)
    assert 0 < killed_at["frames"] < 2048

    resumed = run_train(tmp_path, *overrides, "resume=true")
    output, _ = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, output
    assert f"resumed {checkpoint} at {killed_at['frames']} frames, {killed_at['updates']} updates" in output
    final = load_checkpoint(checkpoint)
    assert final["frames"] == 2048
    assert final["updates"] == 2048 // 32 * 4
    evaluated = sorted({row["strokes"] for row in final["history"]})
    assert evaluated == list(range(0, 2049, 128)), "evaluations every dqn.eval.interval strokes, as without the kill"
    info = json.loads((tmp_path / "run_info.json").read_text())
    assert "resume=true" in info["command"] and len(info["earlier"]) == 1
    assert "resume=true" not in info["earlier"][0]["command"], "the interrupted run's provenance is kept"


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_same_seed_gives_the_same_agent(tmp_path):
    def trained_actor(run_dir: Path, seed: int) -> dict:
        process = run_train(run_dir, f"seed={seed}", "stages.evaluate=false")
        output, _ = process.communicate(timeout=600)
        assert process.returncode == 0, output
        return load_checkpoint(run_dir / "checkpoints" / "dqn_last.pt")["actor"]

    first, again, other = (trained_actor(tmp_path / name, seed) for name, seed in (("a", 0), ("b", 0), ("c", 1)))
    assert all(torch.equal(first[key], again[key]) for key in first)
    assert not all(torch.equal(first[key], other[key]) for key in first)


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_the_double_dqn_stage_called_from_python_depends_on_its_seed_alone(tmp_path):
    """Whatever drew random numbers in the process before it, the stage trains the same agent from the same seed."""
    cfg = compose_config("train", ["+experiment=smoke", "dqn.max_total_strokes=256", "dqn.eval.interval=256"])
    classifier = resolve_checkpoint(cfg.stages.classifier)

    def trained_actor(name: str, draws_before: int) -> dict:
        torch.rand(draws_before)
        return load_checkpoint(run_dqn(cfg, tmp_path / name, None, classifier))["actor"]

    first, again = trained_actor("a", 1), trained_actor("b", 1000)
    assert all(torch.equal(first[key], again[key]) for key in first)


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_smoke_pipeline_with_dagger_and_every_dqfd_switch(tmp_path):
    """The shipped recipe's pieces end to end at toy size: DAgger pre-training, calibration, margin, demonstrations,
    the random shift of samples and replayed transitions."""
    process = run_train(tmp_path, "pretrain.source=dagger", "pretrain.dagger.iterations=2",
                        "pretrain.dagger.rollouts_per_iteration=4", "model.local_reference=true", "model.remaining_ink=true",
                        "model.time_features=true", "dqn.n_steps=3", "dqn.margin.weight=10", "dqn.margin.agent_weight=10",
                        "dqn.margin.agent_weight_end=0", "dqn.eval.keep_best=true", "dqn.demonstrations.share=0.25",
                        "dqn.demonstrations.episodes=4", "dqn.calibration.enabled=true", "dqn.warmup_frames=64",
                        "pretrain.dagger.refine.runs=1", "pretrain.dagger.refine.iterations=1",
                        "pretrain.dagger.refine.epochs=10", "pretrain.max_shift=3", "dqn.max_shift=3", "pretrain.eval.placements=2",
                        "dqn.eval.placements=5", "stages.evaluate=false")
    output, _ = process.communicate(timeout=600)
    assert process.returncode == 0, output
    assert sorted(p.name for p in (tmp_path / "dagger").iterdir()) == ["iteration_0.pt", "iteration_1.pt"]
    # The refinement: from the first run's network, the learner alone, its own schedule; Double-DQN starts from it.
    refined = load_checkpoint(tmp_path / "refine_1" / "checkpoints" / "pretrain.pt")
    assert refined["config"]["pretrain"]["init"] == str(tmp_path / "checkpoints" / "pretrain.pt")
    assert refined["epoch"] == 10 and refined["config"]["pretrain"]["lr"] == 5e-5
    assert sorted(p.name for p in (tmp_path / "refine_1" / "dagger").iterdir()) == ["iteration_0.pt"]
    learner_share = (tmp_path / "refine_1" / "logs" / "pretrain" / "scalars" / "dagger" / "learner_share.csv").read_text()
    assert float(learner_share.split(",")[1]) == 1.0, "beta 0: every move is the learner's"
    assert f"pre-trained network: {tmp_path / 'refine_1' / 'checkpoints' / 'pretrain.pt'}" in output
    scalars = tmp_path / "logs" / "dqn" / "scalars"
    rms_before, rms_after = (float((scalars / "calibration" / f"rms_{when}.csv").read_text().split(",")[1])
                             for when in ("before", "after"))
    assert rms_after < rms_before
    assert (scalars / "train" / "loss_margin.csv").read_text().strip()
    weights = [float(row.split(",")[1]) for row in (scalars / "train" / "agent_margin_weight.csv").read_text().split()]
    assert weights == sorted(weights, reverse=True) and weights[0] < 10 and weights[-1] == 0.0, "annealed to 0 by the end"
    state = load_checkpoint(tmp_path / "checkpoints" / "dqn_last.pt")
    assert state["network"]["time_features"] and state["network"]["remaining_ink"]
    assert state["updates"] == len(range(64, 257, 32)) * 4, "updates start at the batch that reaches the warm-up"
    assert [row["strokes"] for row in state["history"]] == [0, 128, 256, 256]
    best = load_checkpoint(tmp_path / "checkpoints" / "dqn_best.pt")
    scores = [row["eval/similarity"] for row in state["history"]]
    assert best["history"][-1]["eval/similarity"] == max(scores), "the best validation agent is kept"
    assert f"agent checkpoint: {tmp_path / 'checkpoints' / 'dqn_best.pt'}" in output
    assert (tmp_path / "learning_curve.png").stat().st_size > 10_000


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_restarts_from_failed_episodes_train_and_resume_with_their_pool(tmp_path):
    """``dqn.restart``: the smoke agent's unfinished episodes fill the pool, resets start from it, and a
    resumed run carries the pool and the restart count on."""
    overrides = ("dqn.restart.share=0.5", "dqn.restart.per_episode=2", "stages.evaluate=false")
    process = run_train(tmp_path, *overrides)
    output, _ = process.communicate(timeout=600)
    assert process.returncode == 0, output
    first = load_checkpoint(tmp_path / "checkpoints" / "dqn_last.pt")
    pooled = first["restart_pool"]
    assert len(pooled["states"]["step_count"]) > 0 and pooled["restarts"] > 0
    assert int(pooled["states"]["step_count"].max()) < 16, "a restart has moves left"
    restarts_csv = tmp_path / "logs" / "dqn" / "scalars" / "train" / "restarts.csv"
    assert float(restarts_csv.read_text().split()[-1].split(",")[1]) == pooled["restarts"]

    resumed = run_train(tmp_path, *overrides, "dqn.max_total_strokes=384", "resume=true")
    output, _ = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, output
    assert "resumed" in output
    final = load_checkpoint(tmp_path / "checkpoints" / "dqn_last.pt")
    assert final["frames"] == 384
    states, before = final["restart_pool"]["states"], len(pooled["states"]["step_count"])
    assert all(torch.equal(states[key][:before], pooled["states"][key]) for key in states), "the pool goes on"
    counts = [float(row.split(",")[1]) for row in restarts_csv.read_text().split()]
    assert counts == sorted(counts) and counts[-1] == final["restart_pool"]["restarts"] > pooled["restarts"]


@pytest.mark.parametrize("trained_layers", ["all", "fc", "head"])
def test_trained_layers_leave_every_other_layer_without_gradient(trained_layers):
    network = QNetwork()
    freeze_untrained_layers(network, TrainedLayers(trained_layers))
    trained = {name for name, parameter in network.named_parameters() if parameter.requires_grad}
    expected = {"all": {name for name, _ in network.named_parameters()},
                "fc": {f"output_network.{i}.{kind}" for i in (0, 2) for kind in ("weight", "bias")},
                "head": {"output_network.2.weight", "output_network.2.bias"}}[trained_layers]
    assert trained == expected


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_double_dqn_with_frozen_convolutions_keeps_their_pretrained_weights(tmp_path):
    """``dqn.trained_layers=fc``: after the stage's updates both convolution streams hold exactly the weights
    pre-training left, and the fully connected layers have moved."""
    process = run_train(tmp_path, "dqn.trained_layers=fc", "stages.evaluate=false")
    output, _ = process.communicate(timeout=600)
    assert process.returncode == 0, output
    pretrained = load_checkpoint(tmp_path / "checkpoints" / "pretrain.pt")["qnet"]
    agent = load_checkpoint(tmp_path / "checkpoints" / "dqn_last.pt")
    assert agent["updates"] > 0
    trained = {key.split("qnet.", 1)[1]: value for key, value in agent["actor"].items() if "qnet." in key}
    for key, value in pretrained.items():
        same = torch.equal(trained[key], value)
        assert same if key.startswith(("global_network", "local_network")) else not same, key


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_two_seed_multirun_through_the_submitit_launcher(tmp_path):
    """``-m seed=0,1 hydra/launcher=submitit_local``: the code path a SLURM sweep takes, run on this machine."""
    command = [sys.executable, "-m", "torchrl_sketch.train", "-m", "+experiment=smoke", "seed=0,1",
               "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=20", "hydra.launcher.cpus_per_task=1",
               f"hydra.sweep.dir={tmp_path}", "stages.evaluate=false", "logger.backend=null"]
    result = subprocess.run(command, cwd=REPO_ROOT, capture_output=True, text=True, timeout=900,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"}, check=False)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    seeds = {json.loads((tmp_path / job / "run_info.json").read_text())["seed"]: tmp_path / job for job in ("0", "1")}
    assert sorted(seeds) == [0, 1]
    agents = [load_checkpoint(seeds[seed] / "checkpoints" / "dqn_last.pt") for seed in (0, 1)]
    assert all(agent["frames"] == 256 for agent in agents)
    assert not all(torch.equal(agents[0]["actor"][key], agents[1]["actor"][key]) for key in agents[0]["actor"]), \
        "each seed trains its own agent"
    assert list((tmp_path / ".submitit").glob("*/*_log.out")), "submitit ran the jobs and kept their logs"
