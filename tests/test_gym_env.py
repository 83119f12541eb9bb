"""Gymnasium views of SketchEnv: registration, the native vector env, rendering, Gymnasium and
Stable-Baselines3 checkers, and Stable-Baselines3's DQN trained end to end."""

from __future__ import annotations

import inspect
import runpy
import subprocess
import sys
import warnings

import gymnasium as gym
import matplotlib
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from tensordict import TensorDict

from torchrl_sketch import GYM_ID, canvas
from torchrl_sketch.config import compose_config
from torchrl_sketch.data import PAPER_CATEGORIES, build_references, load_category
from torchrl_sketch.envs import SketchEnv, SketchGymEnv, SketchVectorEnv, batched_env, render
from torchrl_sketch.runs import REPO_ROOT

torch.set_num_threads(1)
M = canvas.CANVAS_SIZE


@pytest.fixture(scope="module")
def references():
    drawings = [d for c in ("book", "hammer", "sun", "whale") for d in load_category(None, c, limit=3)]
    return build_references(drawings, PAPER_CATEGORIES)


def act(dx: int, dy: int, pen_down: int) -> int:
    return int(canvas.encode_action(dx, dy, pen_down))


def test_import_registers_the_ids_as_gymnasium_expects():
    """``import torchrl_sketch`` alone registers both entry points, without importing the env code."""
    script = (
        "import sys, gymnasium as gym, torchrl_sketch\n"
        "gym.register_envs(torchrl_sketch)\n"
        "spec = gym.spec(torchrl_sketch.GYM_ID)\n"
        "print(spec.entry_point, spec.vector_entry_point, 'torchrl_sketch.envs' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, cwd=REPO_ROOT)
    assert out.stdout.split() == [
        "torchrl_sketch.envs.gym_env:SketchGymEnv",
        "torchrl_sketch.envs.vector_env:SketchVectorEnv",
        "False",
    ]


def test_make_vec_builds_one_batched_env(references):
    envs = gym.make_vec(GYM_ID, num_envs=6, references=references, total_strokes=5)
    assert isinstance(envs, SketchVectorEnv) and isinstance(envs, gym.vector.VectorEnv)
    assert isinstance(envs.env, SketchEnv) and envs.env.batch_size == torch.Size([6])
    assert envs.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    single = gym.make(GYM_ID, references=references, total_strokes=5)
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space == gym.spaces.Discrete(242)
    assert envs.action_space == gym.spaces.MultiDiscrete([242] * 6)


def test_vector_env_matches_the_batched_env_through_autoresets(references):
    """Same seed, same actions: the vector env's observations and rewards are the TorchRL env's,
    with one next-step autoreset step (reward 0, new episodes) after every horizon."""
    num_envs, horizon, seed = 5, 4, 11
    envs = gym.make_vec(GYM_ID, num_envs=num_envs, references=references, total_strokes=horizon)
    batched = SketchEnv(references, num_envs, pixel_strokes=horizon, total_strokes=horizon, seed=seed)
    actions = np.random.default_rng(0).integers(0, 242, (3 * horizon, num_envs))

    def check(observation, info, td):
        assert envs.observation_space.contains(observation)
        assert np.array_equal(observation["canvas"], canvas.unpack_canvas(td["canvas"]).numpy())
        assert np.array_equal(observation["reference"], canvas.unpack_canvas(td["reference"]).numpy())
        assert np.array_equal(observation["pen"], td["pen"].numpy())
        assert np.array_equal(observation["pen_down"], td["pen_down"].reshape(-1).numpy())
        assert np.array_equal(observation["step"], td["step_count"].numpy())
        assert np.array_equal(info["similarity"], td["similarity"].reshape(-1).numpy())
        assert np.array_equal(info["reference_id"], td["reference_id"].reshape(-1).numpy()) and info["_reference_id"].all()
        assert info["action_mask"].dtype == np.int8 and np.array_equal(info["action_mask"], td["action_mask"].numpy())

    observation, info = envs.reset(seed=seed)
    td = batched.reset()
    check(observation, info, td)
    for episode in range(3):
        for k in range(horizon):
            row = actions[episode * horizon + k]
            observation, reward, terminated, truncated, info = envs.step(row)
            data, td = batched.step_and_maybe_reset(td.set("action", torch.from_numpy(row)))
            check(observation, info, data["next"])
            assert reward.dtype == np.float64 and np.array_equal(reward, data["next", "reward"].reshape(-1).numpy())
            assert np.array_equal(terminated, np.full(num_envs, k == horizon - 1)) and not truncated.any()
        # The autoreset step ignores its actions and shows what the batched env reset to.
        observation, reward, terminated, truncated, info = envs.step(np.zeros(num_envs, dtype=np.int64))
        check(observation, info, td)
        assert (observation["step"] == 0).all() and (observation["canvas"] == 0).all()
        assert not reward.any() and not terminated.any() and not truncated.any()
    assert len(set(info["reference_id"].tolist())) > 1, "the pens draw different references"


def test_autoreset_ignores_the_actions_of_the_reset_step(references):
    outcomes = []
    for reset_action in (act(5, 5, 1), act(-3, 2, 0)):
        envs = gym.make_vec(GYM_ID, num_envs=3, references=references, total_strokes=2)
        envs.reset(seed=0)
        for _ in range(2):
            envs.step(np.full(3, act(4, 0, 1)))
        observation, reward, *_ = envs.step(np.full(3, reset_action))
        outcomes.append((observation, reward))
    (first, first_reward), (second, second_reward) = outcomes
    assert all(np.array_equal(first[key], second[key]) for key in first) and np.array_equal(first_reward, second_reward)


def test_vector_env_reference_images_are_shared_within_an_episode_and_read_only(references):
    envs = gym.make_vec(GYM_ID, num_envs=3, references=references, total_strokes=2)
    first, _ = envs.reset(seed=0)
    second = envs.step(np.full(3, act(5, 0, 1)))[0]
    assert second["reference"] is first["reference"] and not first["reference"].flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        first["reference"][0, 0, 0] = 1
    envs.step(np.full(3, act(5, 0, 1)))
    restarted = envs.step(np.zeros(3, dtype=np.int64))[0]
    assert restarted["reference"] is not first["reference"]
    assert second["canvas"] is not first["canvas"] and second["canvas"].flags.writeable


def test_vector_env_reset_picks_references_and_rejects_bad_input(references):
    envs = gym.make_vec(GYM_ID, num_envs=3, references=references, total_strokes=3)
    observation, info = envs.reset(options={"reference_index": [4, 0, 7]})
    assert info["reference_id"].tolist() == [4, 0, 7]
    expected = canvas.unpack_canvas(references["reference"][torch.tensor([4, 0, 7])]).numpy()
    assert np.array_equal(observation["reference"], expected)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        envs.step(np.zeros(2, dtype=np.int64))
    with pytest.raises(ValueError, match=r"\[0, 242\)"):
        envs.step(np.array([0, 242, 1]))
    with pytest.raises(ValueError, match="reference_index"):
        envs.reset(options={"reset_mask": np.ones(3, bool)})
    with pytest.raises(TypeError, match="one int"):
        envs.reset(seed=[0, 1, 2])


def test_single_env_matches_the_batched_env_step_by_step(references):
    """The Gymnasium env steps through SketchEnv.advance; it must agree with TorchRL's step."""
    env = gym.make(GYM_ID, references=references, total_strokes=30)
    batched = SketchEnv(references, 1, pixel_strokes=30, total_strokes=30, seed=5)
    observation, info = env.reset(seed=5)
    td = batched.reset()
    for action in np.random.default_rng(1).integers(0, 242, 30):
        observation, reward, terminated, truncated, info = env.step(action)
        data, td = batched.step_and_maybe_reset(td.set("action", torch.tensor([action])))
        step = data["next"]
        assert np.array_equal(observation["canvas"], canvas.unpack_canvas(step["canvas"][0]).numpy())
        assert observation["pen"].tolist() == step["pen"][0].tolist()
        assert observation["pen_down"] == int(step["pen_down"]) and observation["step"].tolist() == step["step_count"][0].tolist()
        assert reward == step["reward"].item() and terminated == bool(step["terminated"]) and not truncated
        assert info["similarity"] == step["similarity"].item() and info["reference_id"] == step["reference_id"].item()
        assert np.array_equal(info["action_mask"], step["action_mask"][0].numpy()) and not info["action_mask"].all()
    assert terminated


def test_single_env_rejects_bad_use(references):
    env = SketchGymEnv(references, total_strokes=2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\[0, 242\)"):
        env.step(242)
    with pytest.raises(ValueError, match="integer"):
        env.step(1.5)
    env.step(0)
    env.step(0)
    with pytest.raises(RuntimeError, match="ended after 2 steps"):
        env.step(0)
    observation, info = env.reset(options={"reference_index": 3})
    assert info["reference_id"] == 3
    assert np.array_equal(observation["reference"], canvas.unpack_canvas(references["reference"][3]).numpy())
    with pytest.raises(ValueError, match="render_mode"):
        SketchGymEnv(references, render_mode="ansi")


def test_gymnasium_checker_passes_with_rendering(references):
    env = gym.make(GYM_ID, references=references, total_strokes=6, render_mode="rgb_array")
    check_env(env.unwrapped)


def line_reference(points) -> TensorDict:
    """One reference: a polyline of integer canvas points, the pen starting at its first point."""
    strokes = [np.asarray(points, dtype=np.int64)]
    image = torch.from_numpy(canvas.rasterize_strokes(strokes))
    return TensorDict(reference=canvas.pack_canvas(image)[None], start=torch.tensor([list(points[0])]),
                      category=torch.tensor([0]), batch_size=[1])


def test_rgb_array_shows_reference_ink_and_pen():
    scale = 3
    env = gym.make(GYM_ID, references=line_reference([(20, 40), (60, 40)]), total_strokes=10, render_mode="rgb_array",
                   render_scale=scale)
    env.reset(seed=0)
    for move in (act(5, 0, 1), act(5, 0, 1), act(0, 5, 1)):  # along the line, then off it
        observation, *_ = env.step(move)
    frame = env.render()
    assert frame.shape == (M * scale, M * scale, 3) and frame.dtype == np.uint8
    ink, reference = observation["canvas"].astype(bool), observation["reference"].astype(bool)
    px, py = observation["pen"]
    assert (px, py) == (30, 45)
    rows, cols = np.mgrid[:M, :M]
    far_from_pen = (np.abs(cols - px) > 2) | (np.abs(rows - py) > 2)  # outside the ring
    for mask, expected in [
        (ink & reference, render.INK_ON_REFERENCE),
        (ink & ~reference, render.INK_OFF_REFERENCE),
        (~ink & reference, render.REFERENCE),
        (~ink & ~reference, render.BACKGROUND),
    ]:
        ys, xs = np.nonzero(mask & far_from_pen)
        assert len(ys) > 0, expected
        assert (frame[ys * scale, xs * scale] == expected).all(), expected
    around_pen = frame[(py - 3) * scale : (py + 4) * scale, (px - 3) * scale : (px + 4) * scale]
    assert (around_pen == render.PEN_DOWN).all(-1).any(), "the pen is a red ring after a pen-down move"
    env.step(act(0, 0, 0))
    around_pen = env.render()[(py - 3) * scale : (py + 4) * scale, (px - 3) * scale : (px + 4) * scale]
    assert (around_pen == render.PEN_UP).all(-1).any() and not (around_pen == render.PEN_DOWN).all(-1).any()


def test_vector_env_renders_its_first_envs_as_a_grid(references):
    envs = gym.make_vec(GYM_ID, num_envs=7, references=references, total_strokes=5, render_mode="rgb_array",
                        render_scale=2, render_envs=4)
    envs.reset(seed=0)
    envs.step(np.full(7, act(3, 3, 1)))
    grid = envs.render()
    side = 2 * M
    assert grid.shape == (2 * side + render.GRID_GAP, 2 * side + render.GRID_GAP, 3) and grid.dtype == np.uint8
    single = gym.make(GYM_ID, references=references, total_strokes=5, render_mode="rgb_array", render_scale=2)
    for i in range(4):  # each tile is what the single env shows for that pen's reference and moves
        single.reset(options={"reference_index": int(envs.env.reference_index[i])})
        single.step(act(3, 3, 1))
        top, left = (i // 2) * (side + render.GRID_GAP), (i % 2) * (side + render.GRID_GAP)
        assert np.array_equal(grid[top : top + side, left : left + side], single.render())


def test_human_mode_shows_the_rgb_frame(references):
    matplotlib.use("Agg")
    env = SketchGymEnv(references, total_strokes=5, render_mode="human")
    twin = SketchGymEnv(references, total_strokes=5, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*non-interactive.*")
        for e in (env, twin):
            e.reset(seed=2)
            assert e.step(act(2, -4, 1))[0]["step"].tolist() == [1]
    assert env.render() is None
    assert np.array_equal(np.asarray(env._window.image.get_array()), twin.render())
    env.close()
    assert env._window.figure is None


def test_stable_baselines3_checker_passes(references):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = SketchGymEnv(references, total_strokes=6)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env, warn=True)
    # Its only remarks: 2-D images are neither a flat vector nor a channel-first image.
    remarks = sorted(str(w.message).split(" has an unconventional shape")[0] for w in caught)
    assert remarks == ["Your observation canvas", "Your observation reference"], [str(w.message) for w in caught]


def test_stable_baselines3_dqn_trains_and_evaluates(references):
    from stable_baselines3 import DQN
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    horizon = 20
    env = SketchGymEnv(references, total_strokes=horizon)
    model = DQN("MultiInputPolicy", env, learning_starts=100, buffer_size=1_000, batch_size=32, train_freq=4,
                target_update_interval=100, policy_kwargs={"net_arch": [32]}, seed=0, device="cpu")
    before = [p.detach().clone() for p in model.q_net.parameters()]
    model.learn(total_timesteps=400)
    assert model.num_timesteps == 400 and model.replay_buffer.size() == 400
    assert any(not torch.equal(a, b) for a, b in zip(before, model.q_net.parameters())), "gradient steps were taken"
    stored = model.replay_buffer.observations
    assert stored["canvas"].shape == (1_000, 1, M, M) and stored["canvas"][:400].max() == 1

    # SB3's evaluation sums exactly the rewards the environment pays its greedy actions, over full episodes.
    evaluation = DummyVecEnv([lambda: Monitor(SketchGymEnv(references, total_strokes=horizon))])
    evaluation.seed(7)
    rewards, lengths = evaluate_policy(model, evaluation, n_eval_episodes=1, return_episode_rewards=True)
    assert lengths == [horizon]
    observation, _ = env.reset(seed=7)
    total, done = 0.0, False
    while not done:
        action, _ = model.predict(observation, deterministic=True)
        observation, reward, done, _, _ = env.step(action)
        total += reward
    assert rewards[0] == pytest.approx(total, abs=1e-5)


def test_episode_defaults_agree_with_the_configs(references):
    """The Hydra-free keyword defaults are the values ``conf/`` composes for the paper's environment."""
    cfg = compose_config("train")
    with_theta = batched_env(1, references, theta=lambda canvas_packed, category: torch.zeros(len(category)))
    assert with_theta.pixel_strokes == cfg.env.pixel_strokes and with_theta.total_strokes == cfg.env.total_strokes
    defaults = {name: p.default for name, p in inspect.signature(batched_env).parameters.items()}
    assert defaults["total_strokes"] == cfg.env.total_strokes
    assert defaults["similarity_scale"] == cfg.env.similarity_scale and defaults["step_penalty"] == cfg.env.step_penalty
    assert defaults["slow_threshold"] == cfg.env.slow_threshold and defaults["canvas_size"] == cfg.env.canvas_size
    assert defaults["train_size"] == cfg.data.train_size and defaults["test_fraction"] == cfg.data.test_fraction
    assert defaults["val_fraction"] == cfg.data.val_fraction


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_docs_example_trains_on_make_vec(monkeypatch, capsys):
    """``docs/cleanrl_dqn_vector.py`` runs as a script: episodes end, gradient steps run, SPS is logged."""
    monkeypatch.setattr(sys, "argv", [
        "cleanrl_dqn_vector.py", "--num-envs", "8", "--total-steps", "512", "--learning-starts", "256",
        "--batch-size", "16", "--target-update", "8", "--total-strokes", "16", "--drawings", "16",
    ])
    runpy.run_path(str(REPO_ROOT / "docs" / "cleanrl_dqn_vector.py"), run_name="__main__")
    lines = capsys.readouterr().out.splitlines()
    # 64 vector steps of 8 pens; an episode takes 16 steps plus the autoreset step that starts the next one.
    assert [(line.split()[1], line.split()[3]) for line in lines] == [("8", "128"), ("16", "264"), ("24", "400")], lines
    losses = [float(line.split("loss")[1].split()[0]) for line in lines]
    assert losses[0] == 0.0 and all(loss > 0 for loss in losses[2:]), "learning starts after 256 steps"
    assert all("SPS" in line for line in lines)
