"""The closed-loop expert redraws real sketches from any state with the agent's own 242 actions."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_sketch import canvas
from torchrl_sketch.data import PAPER_CATEGORIES, build_references, drawing_to_canvas, load_category, split_drawings
from torchrl_sketch.envs import SketchEnv
from torchrl_sketch.models import load_agent
from torchrl_sketch.runs import REPO_ROOT
from torchrl_sketch.training.expert import (
    PEN_UP_STAY,
    SketchExpert,
    build_expert,
    expert_plan,
    expert_policy,
    expert_samples,
    plan_length,
    squared_error_count,
    stroke_edges,
)

torch.set_num_threads(1)
TOTAL = 150
MIN_GAIN = 2


def _bank(categories=PAPER_CATEGORIES, per_category=4):
    drawings = [d for c in categories for d in split_drawings(load_category(None, c, limit=120), "test", 0.05)[:per_category]]
    references = build_references(drawings, list(PAPER_CATEGORIES))
    strokes = [drawing_to_canvas(d) for d in drawings]
    return references, strokes


@pytest.fixture(scope="module")
def bank():
    references, strokes = _bank()
    return references, strokes, build_expert(references, strokes, TOTAL, MIN_GAIN)


def _episode(env: SketchEnv, policy, start: TensorDict, steps: int) -> TensorDict:
    return env.rollout(steps, policy, auto_reset=False, tensordict=start, break_when_any_done=False)


def _start(env: SketchEnv) -> TensorDict:
    count = env.batch_size[0]
    return env.reset(TensorDict(reference_index=torch.arange(count), batch_size=[count]))


def test_expert_redraws_real_test_sketches_from_blank(bank):
    references, strokes, expert = bank
    env = SketchEnv(references, len(references), pixel_strokes=TOTAL, total_strokes=TOTAL)
    data = _episode(env, expert_policy(expert), _start(env), TOTAL)
    final = data["next", "similarity"][:, -1, 0]
    assert final.mean() >= 0.98
    fits = torch.tensor([plan_length(item) <= TOTAL for item in strokes])
    assert fits.sum() > len(fits) // 2 and (final[fits] == 1.0).all(), "a sketch within the budget is redrawn exactly"
    moves = torch.stack(canvas.decode_action(data["action"])[:2], -1)
    pens = data["pen"]
    assert torch.equal(data["next", "pen"], pens + moves), "no move is ever clamped: the pen never leaves the canvas"


def test_expert_is_at_least_as_good_as_the_open_loop_tracer(bank):
    references, _, expert = bank
    compared = expert.compare_with_plan(references)
    env = SketchEnv(references, len(references), pixel_strokes=TOTAL, total_strokes=TOTAL)
    final = _episode(env, expert_policy(expert), _start(env), TOTAL)["next", "similarity"][:, -1, 0]
    assert (final >= compared["plan"] - 1e-6).all() and (final >= compared["closed_loop"] - 1e-6).all()
    assert final.mean() > compared["plan"].mean(), "choosing the nearest stroke saves moves on long sketches"


def test_expert_finishes_what_an_agent_half_drew(bank):
    references, strokes, expert = bank
    agent = load_agent(REPO_ROOT / "checkpoints" / "agent_dqn.pt")
    halves = []
    for _ in range(2):  # two environments in the same state: the agent's greedy first 50 moves
        env = SketchEnv(references, len(references), pixel_strokes=TOTAL, total_strokes=TOTAL)
        halves.append((env, _episode(env, agent, _start(env), 50)[:, -1]["next"]))
    (agent_env, half), (expert_env, same_half) = halves
    assert (half["step_count"] == 50).all() and torch.equal(half["canvas"], same_half["canvas"])
    agent_alone = _episode(agent_env, agent, half, TOTAL - 50)["next", "similarity"][:, -1, 0]
    final = _episode(expert_env, expert_policy(expert), same_half, TOTAL - 50)["next"][:, -1]
    # The expert only adds reference ink: it never lowers what the agent had reached, and it ends
    # above the agent's own continuation on average (the agent's wrong ink stays).
    assert (final["similarity"][:, 0] >= half["similarity"][:, 0] - 1e-6).all()
    assert final["similarity"].mean() > agent_alone.mean() and final["similarity"].mean() >= 0.95
    # Where the budget allows, nothing the expert would still draw is left.
    fits = torch.tensor([plan_length(item) <= 60 for item in strokes])
    assert fits.any()
    left = expert(final["canvas"], final["reference"], final["pen"], final["step_count"], final["reference_id"])
    assert (left[fits] == PEN_UP_STAY).all()


def test_expert_lifts_the_pen_and_travels_to_the_next_stroke():
    strokes = [np.array([[10, 10], [30, 10]]), np.array([[60, 60], [70, 70]])]
    image = torch.from_numpy(canvas.rasterize_strokes(strokes))
    references = TensorDict(reference=canvas.pack_canvas(image)[None], start=torch.tensor([[10, 10]]),
                            category=torch.tensor([0]), batch_size=[1])
    expert = SketchExpert([strokes], 40, MIN_GAIN)
    env = SketchEnv(references, 1, pixel_strokes=40, total_strokes=40)
    data = _episode(env, expert_policy(expert), env.reset(), 40)[0]
    _, _, pen_down = canvas.decode_action(data["action"])
    assert pen_down[:4].tolist() == [1, 1, 1, 1], "the first stroke is drawn first"
    travel = pen_down[4:] == 0
    first_travel = int(torch.nonzero(travel)[0])
    assert first_travel == 0 and int(travel[: first_travel + 12].sum()) >= 6, "then the pen lifts and travels"
    assert torch.equal(data["next", "canvas"][-1], references["reference"][0])
    assert data["next", "similarity"][-1].item() == 1.0


def test_expert_starts_anywhere_and_goes_to_the_nearest_missing_ink():
    strokes = [np.array([[10, 40], [20, 40]]), np.array([[70, 40], [60, 40]])]
    image = torch.from_numpy(canvas.rasterize_strokes(strokes))
    packed = canvas.pack_canvas(image)[None]
    expert = SketchExpert([strokes], 40, MIN_GAIN)
    blank = torch.zeros_like(packed)
    action = expert(blank, packed, torch.tensor([[55, 45]]), torch.tensor([[3]]), torch.tensor([[0]]))
    assert canvas.decode_action(int(action)) == (5, -5, 0), "towards (60, 40), the closer stroke's end"
    on_end = expert(blank, packed, torch.tensor([[60, 40]]), torch.tensor([[3]]), torch.tensor([[0]]))
    assert canvas.decode_action(int(on_end)) == (5, 0, 1), "drawn backwards from the end the pen is on"


def test_squared_error_count_matches_the_images(bank):
    references, _, _ = bank
    noise = canvas.pack_canvas(torch.rand(len(references), 84, 84) < 0.1)
    expected = canvas.squared_error(canvas.unpack_canvas(noise), canvas.unpack_canvas(references["reference"]))
    assert torch.equal(squared_error_count(noise, references["reference"]), expected.long())


def test_edges_are_the_moves_that_rasterise_the_reference():
    drawing = load_category(None, "bus", limit=1)[0]
    strokes = drawing_to_canvas(drawing)
    edges = stroke_edges(strokes)
    assert (np.abs(edges[:, 2:] - edges[:, :2]) <= canvas.MAX_STEP).all()
    redrawn = canvas.rasterize_strokes([edge.reshape(2, 2) for edge in edges])
    assert np.array_equal(redrawn, canvas.rasterize_strokes(strokes))


def test_open_loop_plans_are_padded_and_truncated_to_the_budget():
    strokes = [np.array([[5, 5], [80, 5]])]
    assert plan_length(strokes) == 15
    plan = expert_plan(strokes, 20)
    assert plan.shape == (20,) and (plan[15:] == PEN_UP_STAY).all()
    assert expert_plan(strokes, 10).tolist() == plan[:10].tolist()


def test_demonstrations_pair_each_observation_with_the_expert_action(bank):
    references, _, expert = bank
    chosen = torch.tensor([3, 0, 7])
    samples = expert_samples(references, expert, 40, chosen)
    assert samples.batch_size == torch.Size([3 * 40])
    assert torch.equal(samples["step_count"].reshape(3, 40), torch.arange(40).expand(3, 40))
    first = samples.reshape(3, 40)[:, 0]
    assert not first["canvas"].any() and torch.equal(first["pen"], references["start"][chosen])
    assert torch.equal(first["reference"], references["reference"][chosen])
    relabelled = expert(samples["canvas"], samples["reference"], samples["pen"], samples["step_count"],
                        samples["reference_id"])
    assert torch.equal(relabelled, samples["action"])
