"""SketchEnv: specs, rewards of Eq. 4-6, pen geometry, batching, resets, seeding, observation streams."""

from __future__ import annotations

import math

import cv2
import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from torchrl_sketch import canvas
from torchrl_sketch.data import PAPER_CATEGORIES, build_references, load_category, translate_references
from torchrl_sketch.envs import GYM_ID, SketchEnv, expand_observation
from torchrl_sketch.envs.observation import translated_at_random

torch.set_num_threads(1)
M = canvas.CANVAS_SIZE
PIXEL_SCALE = 1000.0 / (M * M)


def real_references(categories=("book", "hammer", "sun"), per_category=3) -> TensorDict:
    drawings = [d for c in categories for d in load_category(None, c, limit=per_category)]
    return build_references(drawings, PAPER_CATEGORIES)


def line_references(points, start=None) -> TensorDict:
    """One reference: a polyline of integer canvas points, the pen starting at its first point."""
    strokes = [np.asarray(points, dtype=np.int64)]
    image = torch.from_numpy(canvas.rasterize_strokes(strokes))
    first = strokes[0][0] if start is None else np.asarray(start)
    return TensorDict(
        reference=canvas.pack_canvas(image)[None],
        start=torch.tensor([first.tolist()]),
        category=torch.tensor([0]),
        batch_size=[1],
    )


def ink_fraction(canvas_packed: torch.Tensor, category: torch.Tensor) -> torch.Tensor:
    """A real Theta in [0, 1]: the fraction of inked pixels."""
    return canvas.unpack_canvas(canvas_packed).float().mean((-2, -1))


def step(env: SketchEnv, td: TensorDict, action) -> tuple[TensorDict, TensorDict]:
    td.set("action", torch.as_tensor(action, dtype=torch.int64).reshape(env.batch_size))
    return env.step_and_maybe_reset(td)


def act(dx: int, dy: int, pen_down: int) -> int:
    return int(canvas.encode_action(dx, dy, pen_down))


def test_check_env_specs_pixel_and_classifier_phases():
    references = real_references()
    check_env_specs(SketchEnv(references, 4, pixel_strokes=12, total_strokes=12, seed=0))
    check_env_specs(SketchEnv(references, 4, pixel_strokes=5, total_strokes=12, theta=ink_fraction, seed=0))


def test_invalid_configuration_is_rejected():
    references = real_references()
    with pytest.raises(ValueError, match="theta is None"):
        SketchEnv(references, 2, pixel_strokes=100, total_strokes=150)
    with pytest.raises(ValueError, match="pixel_strokes"):
        SketchEnv(references, 2, pixel_strokes=151, total_strokes=150)
    with pytest.raises(KeyError, match="start"):
        SketchEnv(references.exclude("start"), 2, pixel_strokes=10, total_strokes=10)
    bad = references.clone()
    bad["start"][1] = torch.tensor([M, 3])
    with pytest.raises(ValueError, match=r"\[1\]"):
        SketchEnv(bad, 2, pixel_strokes=10, total_strokes=10)


def opencv_line(start, end, pad: int = 8) -> np.ndarray:
    """The reference line model by hand: ``cv2.line`` on a larger canvas, cropped (clipped at the border)."""
    big = np.zeros((M + 2 * pad, M + 2 * pad), np.uint8)
    cv2.line(big, (start[0] + pad, start[1] + pad), (end[0] + pad, end[1] + pad), 1, canvas.LINE_THICKNESS, cv2.LINE_8)
    return big[pad:-pad, pad:-pad]


def expected_reward(before: np.ndarray, ink: np.ndarray, reference: np.ndarray, slow: bool) -> tuple[float, np.ndarray]:
    """Eq. 5-6 by hand: the change of alpha * sum((R - C)^2) / M^2, minus P_step for a slow move."""
    after = before | ink
    error = lambda c: float(((reference.astype(int) - c) ** 2).sum())
    return (error(before) - error(after)) * PIXEL_SCALE - 0.02 * slow, after


def test_stroke_over_reference_pays_similarity_gain():
    references = line_references([(20, 40), (60, 40)])
    reference = canvas.unpack_canvas(references["reference"][0]).numpy()
    env = SketchEnv(references, 1, pixel_strokes=10, total_strokes=10, seed=0)
    td = env.reset()
    assert td["similarity"].item() == 0.0
    data, td = step(env, td, act(5, 0, 1))
    reward, drawn = expected_reward(np.zeros_like(reference), opencv_line((20, 40), (25, 40)), reference, slow=False)
    assert reward > 0, "every new pixel lies on the reference line"
    assert data["next", "reward"].item() == pytest.approx(reward, abs=1e-5)
    assert data["next", "similarity"].item() == pytest.approx(drawn.sum() / reference.sum())
    data, td = step(env, td, act(4, 0, 1))
    reward, drawn = expected_reward(drawn, opencv_line((25, 40), (29, 40)), reference, slow=True)
    assert data["next", "reward"].item() == pytest.approx(reward, abs=1e-5), "|dx| = 4 < 5 is slow"
    assert np.array_equal(canvas.unpack_canvas(data["next", "canvas"][0]).numpy(), drawn)


def test_ink_off_reference_and_pen_up_moves():
    references = line_references([(20, 40), (60, 40)])
    reference = canvas.unpack_canvas(references["reference"][0]).numpy()
    env = SketchEnv(references, 1, pixel_strokes=10, total_strokes=10, seed=0)
    td = env.reset()
    data, td = step(env, td, act(0, 5, 1))
    reward, _ = expected_reward(np.zeros_like(reference), opencv_line((20, 40), (20, 45)), reference, slow=False)
    assert reward < 0, "ink off the reference line raises the error"
    assert data["next", "reward"].item() == pytest.approx(reward, abs=1e-5)
    data, td = step(env, td, act(0, 0, 0))
    assert data["next", "reward"].item() == pytest.approx(-0.02)
    data, td = step(env, td, act(5, -5, 0))
    assert data["next", "reward"].item() == 0.0
    assert td["pen"].tolist() == [[25, 40]]


def test_classifier_phase_pays_theta_of_the_new_canvas():
    env = SketchEnv(real_references(), 3, pixel_strokes=2, total_strokes=4, theta=ink_fraction, seed=1)
    td = env.reset()
    for k in range(4):
        data, td = step(env, td, torch.full((3,), act(5, 5, 1)))
        reward, after = data["next", "reward"], data["next"]
        if k < 2:
            assert not torch.allclose(reward.squeeze(1), ink_fraction(after["canvas"], None))
        else:
            assert torch.allclose(reward.squeeze(1), ink_fraction(after["canvas"], None))
    assert data["next", "terminated"].all() and data["next", "done"].all()
    assert (td["step_count"] == 0).all(), "the episode restarts after total_strokes steps"


def test_every_action_moves_and_inks_as_documented():
    centre = (40, 40)
    env = SketchEnv(line_references([centre, (41, 41)]), canvas.NUM_ACTIONS, pixel_strokes=1, total_strokes=1)
    data = env.step(env.reset().set("action", torch.arange(canvas.NUM_ACTIONS)))
    actions = torch.arange(canvas.NUM_ACTIONS)
    dx, dy, pen_down = canvas.decode_action(actions)
    assert torch.equal(data["next", "pen"], torch.stack([40 + dx, 40 + dy], 1))
    assert torch.equal(data["next", "pen_down"].squeeze(1), pen_down.bool())
    drawn = canvas.unpack_canvas(data["next", "canvas"]).numpy()
    for action in range(canvas.NUM_ACTIONS):
        expected = np.zeros((M, M), np.uint8)
        if pen_down[action]:
            cv2.line(expected, centre, (40 + int(dx[action]), 40 + int(dy[action])), 1, canvas.LINE_THICKNESS, cv2.LINE_8)
        assert np.array_equal(drawn[action], expected), f"action {action}"
    right = act(3, 0, 1)
    assert data["next", "pen"][right].tolist() == [43, 40]
    rows, cols = np.nonzero(drawn[right])
    assert cols.max() > 42 and cols.min() >= 39 and rows.mean() == pytest.approx(40.0), "dx > 0 goes right"
    down = act(0, 2, 1)
    rows, cols = np.nonzero(drawn[down])
    assert rows.max() > 41 and rows.min() >= 39 and cols.mean() == pytest.approx(40.0), "dy > 0 goes down the rows"


def test_targets_are_clamped_at_the_border():
    env = SketchEnv(line_references([(1, 82), (2, 82)]), 1, pixel_strokes=5, total_strokes=5, seed=0)
    td = env.reset()
    data, td = step(env, td, act(-5, 5, 1))
    assert td["pen"].tolist() == [[0, 83]]
    image = canvas.unpack_canvas(data["next", "canvas"])[0].numpy()
    assert np.array_equal(image, opencv_line((1, 82), (0, 83))), "the move actually made is (-1, +1), clipped"
    reference = canvas.unpack_canvas(env.references["reference"][0]).numpy()
    reward, _ = expected_reward(np.zeros_like(image), image, reference, slow=True)
    assert data["next", "reward"].item() == pytest.approx(reward, abs=1e-5)
    data, td = step(env, td, act(-5, 5, 1))
    assert td["pen"].tolist() == [[0, 83]] and data["next", "reward"].item() == pytest.approx(-0.02)


def test_batched_and_single_envs_agree_step_by_step():
    references = real_references()
    batched = SketchEnv(references, 8, pixel_strokes=40, total_strokes=40, seed=3)
    td = batched.reset()
    singles = [SketchEnv(references[int(i) : int(i) + 1], 1, pixel_strokes=40, total_strokes=40) for i in batched.reference_index]
    single_tds = [env.reset() for env in singles]
    actions = torch.randint(canvas.NUM_ACTIONS, (30, 8), generator=torch.Generator().manual_seed(0))
    for row in actions:
        data, td = step(batched, td, row)
        for i, env in enumerate(singles):
            single_data, single_tds[i] = step(env, single_tds[i], row[i : i + 1])
            for key in ("canvas", "pen", "pen_down", "reward", "similarity", "step_count", "category"):
                assert torch.equal(data["next", key][i], single_data["next", key][0]), key


def test_partial_reset_only_resets_masked_envs():
    references = real_references()
    env = SketchEnv(references, 6, pixel_strokes=50, total_strokes=50, seed=0)
    td = env.reset()
    generator = torch.Generator().manual_seed(1)
    for _ in range(5):
        _, td = step(env, td, torch.randint(canvas.NUM_ACTIONS, (6,), generator=generator))
    before = td.clone()
    mask = torch.tensor([True, False, True, False, False, False])
    after = env.reset(td.clone().set("_reset", mask.unsqueeze(1)))
    assert (after[~mask] == before[~mask].select(*after.keys())).all()
    reset = after[mask]
    assert (reset["step_count"] == 0).all() and (reset["canvas"] == 0).all() and not reset["pen_down"].any()
    assert torch.equal(reset["pen"], references["start"][env.reference_index[mask]])
    assert torch.equal(reset["reference"], references["reference"][env.reference_index[mask]])
    assert (reset["similarity"] == 0).all()


def rollout(seed: int, steps: int = 45) -> TensorDict:
    env = SketchEnv(real_references(), 16, pixel_strokes=20, total_strokes=20, seed=seed)
    torch.manual_seed(seed)
    return env.rollout(steps, break_when_any_done=False)


def test_same_seed_reproduces_everything():
    first, second = rollout(7), rollout(7)
    assert (first == second).all()
    assert not torch.equal(first["reference"], rollout(8)["reference"])


def test_incremental_similarity_matches_recomputation():
    data = rollout(2, steps=60)["next"]
    generated, reference = canvas.unpack_canvas(data["canvas"]), canvas.unpack_canvas(data["reference"])
    assert torch.allclose(data["similarity"].squeeze(-1), canvas.similarity(generated, reference), atol=1e-5)
    assert (data["similarity"] < 1).all() and (data["similarity"] > -10).all()


def test_expand_observation_channels():
    td = TensorDict(
        canvas=canvas.pack_canvas(torch.eye(M, dtype=torch.uint8)).expand(2, 3, -1),
        reference=canvas.pack_canvas(torch.ones(M, M, dtype=torch.uint8)).expand(2, 3, -1),
        pen=torch.tensor([40, 30]).expand(2, 3, 2).clone(),
        pen_down=torch.tensor([[[True], [False], [True]]] * 2),
        batch_size=[2, 3],
    )
    td["pen"][1, 2] = torch.tensor([0, 0])
    global_stream, local_stream = expand_observation(td)
    assert global_stream.shape == (2, 3, 4, M, M) and global_stream.dtype == torch.float32
    assert local_stream.shape == (2, 3, 1, 11, 11)
    assert torch.equal(global_stream[0, 0, 0], torch.eye(M)) and (global_stream[..., 1, :, :] == 1).all()
    assert global_stream[0, 0, 2, 20, 10].item() == pytest.approx(math.sqrt(30**2 + 10**2) / M)
    assert global_stream[0, 0, 2, 30, 40] == 0
    assert (global_stream[0, 0, 3] == 1).all() and (global_stream[0, 1, 3] == 0).all()
    assert torch.equal(local_stream[0, 0, 0], torch.eye(M)[25:36, 35:46])
    corner = local_stream[1, 2, 0]
    assert (corner[:5] == 0).all() and (corner[:, :5] == 0).all()
    assert torch.equal(corner[5:, 5:], torch.eye(6))


def test_gymnasium_env_passes_the_checker_and_terminates():
    env = gymnasium.make(GYM_ID, references=real_references(), total_strokes=8)
    check_env(env.unwrapped)
    observation, info = env.reset(seed=3)
    assert observation["canvas"].shape == (M, M) and observation["canvas"].max() == 0
    assert observation["reference"].dtype == np.uint8 and observation["reference"].max() == 1
    for k in range(8):
        observation, _, terminated, truncated, info = env.step(act(5, 0, 1))
        assert terminated == (k == 7) and not truncated
    generated, reference = observation["canvas"].astype(int), observation["reference"].astype(int)
    assert generated.sum() > 0 and observation["step"].tolist() == [8]
    assert info["similarity"] == pytest.approx(1 - ((generated - reference) ** 2).sum() / reference.sum())


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_gymnasium_default_loads_the_paper_categories():
    env = gymnasium.make(GYM_ID, train_size=8)
    references = env.unwrapped.env.references
    assert sorted(references["category"].tolist()) == list(range(8))


def test_reset_can_pick_the_references():
    references = real_references()
    env = SketchEnv(references, 3, pixel_strokes=10, total_strokes=10, seed=0)
    chosen = torch.tensor([4, 0, 8])
    td = env.reset(TensorDict(reference_index=chosen, batch_size=[3]))
    assert torch.equal(env.reference_index, chosen)
    assert torch.equal(td["reference"], references["reference"][chosen])
    assert torch.equal(td["pen"], references["start"][chosen])
    with pytest.raises(IndexError, match="reference_index"):
        env.reset(TensorDict(reference_index=torch.tensor([0, 1, 9]), batch_size=[3]))


def test_tensors_handed_out_are_never_modified():
    """Replay buffers and rollouts keep the step outputs: later steps and resets must not write into them."""
    env = SketchEnv(real_references(), 4, pixel_strokes=12, total_strokes=12, seed=0)
    td = env.reset()
    kept = [(td, td.clone())]
    generator = torch.Generator().manual_seed(0)
    for _ in range(30):  # two automatic resets
        data, td = step(env, td, torch.randint(canvas.NUM_MOVES, 2 * canvas.NUM_MOVES, (4,), generator=generator))
        kept.append((data, data.clone()))
    assert not torch.equal(kept[5][0]["next", "canvas"], kept[6][0]["next", "canvas"]), "the pens drew"
    for handed_out, snapshot in kept:  # (TorchRL itself adds "action" to the tensordict it is given)
        assert (handed_out.select(*snapshot.keys(True, True)) == snapshot).all()


def test_action_mask_rules_out_pen_up_returns_until_the_canvas_changes():
    references = line_references([(20, 40), (60, 40)])
    env = SketchEnv(references, 1, pixel_strokes=10, total_strokes=10, seed=0)
    td = env.reset()
    mask = td["action_mask"][0]
    assert mask.shape == (canvas.NUM_ACTIONS,) and mask.dtype == torch.bool
    assert not mask[act(0, 0, 0)], "staying pen-up returns to where the pen stands"
    assert mask[act(3, 0, 0)] and mask[canvas.NUM_MOVES:].all(), "other pen-up moves and every pen-down move are open"
    _, td = step(env, td, act(3, 0, 0))  # pen up to (23, 40): the canvas is unchanged
    _, td = step(env, td, act(0, 4, 0))  # pen up to (23, 44)
    mask = td["action_mask"][0]
    assert not mask[act(-3, -4, 0)] and not mask[act(0, -4, 0)], "both earlier positions are ruled out"
    assert mask[act(-3, 0, 0)], "a position not yet visited stays open"
    _, td = step(env, td, act(0, -4, 1))  # pen down back onto the line: inks (23, 41..43) and (23, 40) is on it
    assert td["canvas"].any()
    mask = td["action_mask"][0]
    assert not mask[act(0, 0, 0)] and mask[act(0, 4, 0)], "new ink forgets the earlier positions"
    assert env.visited.sum().item() == 1


def test_action_mask_at_the_border_and_after_partial_resets():
    references = line_references([(0, 0), (10, 0)])
    env = SketchEnv(references, 2, pixel_strokes=10, total_strokes=10, seed=0)
    td = env.reset()
    mask = td["action_mask"][0]
    # From the corner every move up or left is clamped back onto the pen: ruled out like staying.
    assert not mask[act(-3, 0, 0)] and not mask[act(0, -5, 0)] and not mask[act(-2, -2, 0)]
    assert mask[act(3, 3, 0)]
    _, td = step(env, td, torch.tensor([act(4, 4, 0), act(4, 4, 0)]))
    after = env.reset(td.clone().set("_reset", torch.tensor([[True], [False]])))
    assert env.visited[0].sum().item() == 1 and env.visited[1].sum().item() == 2
    assert after["action_mask"][0, act(4, 4, 0)] and not after["action_mask"][1, act(-4, -4, 0)]


def test_a_state_moved_one_pixel_draws_the_same_moves_one_pixel_away():
    """``copy_moved`` puts an episode, moved by a pixel, over the references moved as much: the same
    similarity, and the same actions keep drawing the same strokes one pixel away (the dynamics are
    translation-equivariant; so is the revisit mask where no move reaches the border). Ink the move would take off the canvas
    is refused, naming the row."""
    references = real_references()
    count = len(references)
    index = TensorDict(reference_index=torch.arange(count), batch_size=[count])
    episode = SketchEnv(references, count, pixel_strokes=20, total_strokes=20, seed=0)
    episode.reset(index)
    generator = torch.Generator().manual_seed(0)

    def toward_the_middle():  # random strokes and travels that stay away from the border
        step = torch.randint(0, 4, (count, 2), generator=generator) * torch.sign(M // 2 - episode.observe()["pen"])
        pen_down = torch.randint(0, 2, (count,), generator=generator).bool()
        return canvas.encode_action(step[:, 0], step[:, 1], pen_down)

    for _ in range(5):
        episode.advance(toward_the_middle())
    moved_references = translate_references(references, 1, 0)
    assert torch.equal(moved_references["start"], references["start"] + torch.tensor([1, 0]))
    assert torch.equal(translate_references(moved_references, -1, 0)["reference"], references["reference"])
    moved = SketchEnv(moved_references, count, pixel_strokes=20, total_strokes=20, seed=0)
    moved.reset(index)
    moved.copy_moved(episode, 1, 0)
    for made in range(6):
        if made:
            action = toward_the_middle()
            episode.advance(action)
            moved.advance(action)
        original, copy = episode.observe(), moved.observe()
        assert torch.equal(copy["similarity"], original["similarity"])
        assert torch.equal(copy["canvas"], canvas.translate_packed(original["canvas"], 1, 0))
        assert torch.equal(copy["pen"], original["pen"] + torch.tensor([1, 0]))
        inside = ((original["pen"] > canvas.PATCH_SIZE // 2) & (copy["pen"] < M - 1 - canvas.PATCH_SIZE // 2)).all(1)
        assert torch.equal(copy["action_mask"][inside], original["action_mask"][inside]) and inside.any()
    some = torch.tensor([2, 0])  # a subset of the episodes, over their own references moved
    subset = SketchEnv(translate_references(references[some], 0, 1), 2, pixel_strokes=20, total_strokes=20)
    subset.reset(TensorDict(reference_index=torch.arange(2), batch_size=[2]))
    subset.copy_moved(episode, 0, 1, some)
    assert torch.equal(subset.observe()["similarity"], episode.observe()["similarity"][some])
    at_the_edge = SketchEnv(line_references([(M - 1, 40), (M - 1, 50)]), 1, pixel_strokes=20, total_strokes=20)
    at_the_edge.reset(TensorDict(reference_index=torch.tensor([0]), batch_size=[1]))
    assert at_the_edge.movable(-1, 0).tolist() == [True] and at_the_edge.movable(1, 0).tolist() == [False]
    beside = SketchEnv(line_references([(M - 2, 40), (M - 2, 50)]), 1, pixel_strokes=20, total_strokes=20)
    with pytest.raises(ValueError, match=r"environments \[0\] off the 84x84 canvas"):
        beside.copy_moved(at_the_edge, 1, 0)
    edge = torch.zeros(2, M, M, dtype=torch.uint8)
    edge[1, 40, M - 1] = 1
    with pytest.raises(ValueError, match=r"takes ink off the 84x84 canvas in rows \[1\]"):
        canvas.translate_packed(canvas.pack_canvas(edge), 1, 0)


def test_a_random_shift_moves_each_transition_as_one_sketch():
    """``translated_at_random`` (``dqn.max_shift``): each replayed transition is moved by its own shift,
    state and next state alike, and so is exactly the transition of the sketch drawn that much further
    over: the same ink, the same local patch, the global planes translated. No ink or pen crosses an
    edge, the shifts stay within ``max_shift``, the same generator seed moves the same way, and a
    shift of 0 leaves the batch as it was."""
    references = real_references()
    count = len(references)
    env = SketchEnv(references, count, pixel_strokes=20, total_strokes=20, seed=0)
    td = env.reset(TensorDict(reference_index=torch.arange(count), batch_size=[count]))
    generator = torch.Generator().manual_seed(0)
    for _ in range(6):
        action = torch.randint(canvas.NUM_ACTIONS, (count,), generator=generator)
        transition = env.step(td.set("action", action))
        td = transition["next"].clone()
    moved = translated_at_random(transition, 3, torch.Generator().manual_seed(1))
    shift = moved["pen"] - transition["pen"]
    assert torch.equal(moved["next", "pen"] - transition["next", "pen"], shift), "the next state moves with its state"
    assert shift.abs().max() <= 3 and (shift != 0).any(1).float().mean() > 0.5
    for row, (dx, dy) in enumerate(shift.tolist()):
        for prefix in ((), ("next",)):
            for key in ("canvas", "reference"):
                expected = canvas.translate_packed(transition[(*prefix, key)][row : row + 1], dx, dy)
                assert torch.equal(moved[(*prefix, key)][row : row + 1], expected), (row, prefix, key)
    before, after = (expand_observation(t, local_reference=True, remaining_ink=True) for t in (transition, moved))
    assert torch.equal(after[1], before[1]), "the local patches around the pen are the same"
    row, (dx, dy) = 0, shift[0].tolist()
    assert (dx, dy) != (0, 0) and torch.equal(after[0][row, :2].roll((-dy, -dx), (-2, -1)), before[0][row, :2])
    again = translated_at_random(transition, 3, torch.Generator().manual_seed(1))
    assert torch.equal(again["pen"], moved["pen"]) and torch.equal(again["canvas"], moved["canvas"])
    unmoved = translated_at_random(transition, 0, torch.Generator().manual_seed(1))
    assert all(torch.equal(unmoved[key], transition[key]) for key in ("canvas", "reference", "pen"))

    at_the_edge = SketchEnv(line_references([(M - 1, 40), (M - 1, 50)]), 1, pixel_strokes=20, total_strokes=20)
    edge = at_the_edge.reset(TensorDict(reference_index=torch.tensor([0]), batch_size=[1]))
    edge_generator = torch.Generator().manual_seed(2)
    shifts = torch.cat([translated_at_random(edge, 3, edge_generator)["pen"] - edge["pen"] for _ in range(64)])
    assert shifts[:, 0].max() == 0 and shifts[:, 0].min() == -3, "ink on the right edge only moves left"
    assert set(shifts[:, 1].tolist()) == {-3, -2, -1, 0, 1, 2, 3}
