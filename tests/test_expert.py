"""The scripted expert retraces references through SketchEnv with the agent's own actions."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from torchrl_sketch import canvas
from torchrl_sketch.data import PAPER_CATEGORIES, build_references, drawing_to_canvas, load_category
from torchrl_sketch.envs import SketchEnv
from torchrl_sketch.training.expert import (
    EXPERT_KEY,
    PEN_UP_STAY,
    expert_actions,
    expert_plan,
    expert_policy,
    expert_samples,
    plan_length,
    with_expert_actions,
)

torch.set_num_threads(1)
TOTAL = 150


def expert_rollout(references: TensorDict, num_envs: int, total_strokes: int = TOTAL, seed: int = 0) -> TensorDict:
    env = SketchEnv(
        references, num_envs, pixel_strokes=total_strokes, total_strokes=total_strokes, seed=seed, carry_keys=(EXPERT_KEY,)
    )
    data = env.rollout(total_strokes, expert_policy())
    return data, env.reference_index


def test_expert_retraces_a_simple_reference_exactly():
    strokes = [np.array([[10, 10], [50, 10], [50, 60]]), np.array([[70, 70]]), np.array([[20, 70], [30, 78]])]
    image = torch.from_numpy(canvas.rasterize_strokes(strokes))
    references = TensorDict(
        reference=canvas.pack_canvas(image)[None], start=torch.tensor([[10, 10]]), category=torch.tensor([0]), batch_size=[1]
    )
    references = with_expert_actions(references, [strokes], TOTAL)
    data, _ = expert_rollout(references, 1)
    final = data["next"][0, -1]
    assert final["similarity"].item() == 1.0
    assert torch.equal(final["canvas"], references["reference"][0])
    plan = references[EXPERT_KEY][0]
    assert (plan[plan_length(strokes) :] == PEN_UP_STAY).all()
    assert canvas.decode_action(int(plan[0])) == (5, 0, 1), "the plan starts drawing at the first point"


def test_expert_on_real_sketches_matches_the_fitting_ones_exactly():
    drawings = [d for c in ("triangle", "book", "sun") for d in load_category(None, c, limit=8)]
    references = with_expert_actions(build_references(drawings, PAPER_CATEGORIES), drawings, TOTAL)
    lengths = torch.tensor([plan_length(drawing_to_canvas(d)) for d in drawings])
    data, index = expert_rollout(references, 48, seed=1)
    similarity = data["next", "similarity"][:, -1, 0]
    fits = lengths[index] <= TOTAL
    assert fits.any() and (~fits).any(), "the sample should hold sketches within and beyond the budget"
    assert (similarity[fits] == 1.0).all()
    assert similarity.mean() > 0.9 and (similarity[~fits] > 0.5).all()


def test_plans_are_padded_and_truncated_to_the_budget():
    strokes = [np.array([[5, 5], [80, 5]])]
    assert plan_length(strokes) == 15
    plan = expert_plan(strokes, 20)
    assert plan.shape == (20,) and (plan[15:] == PEN_UP_STAY).all()
    assert expert_plan(strokes, 10).tolist() == plan[:10].tolist()
    drawing = load_category(None, "hammer", limit=1)[0]
    from_drawing = expert_actions([drawing], TOTAL)
    from_strokes = expert_actions([drawing_to_canvas(drawing)], TOTAL)
    assert from_drawing.dtype == torch.int64 and torch.equal(from_drawing, from_strokes)


def test_expert_policy_follows_partial_resets():
    drawings = load_category(None, "triangle", limit=4)
    references = with_expert_actions(build_references(drawings, PAPER_CATEGORIES), drawings, 60)
    env = SketchEnv(references, 4, pixel_strokes=60, total_strokes=60, seed=2, carry_keys=(EXPERT_KEY,))
    data = env.rollout(120, expert_policy(), break_when_any_done=False)
    plans = data[EXPERT_KEY]
    steps = data["step_count"].squeeze(-1)
    assert torch.equal(data["action"], plans.gather(-1, steps.unsqueeze(-1)).squeeze(-1))
    assert (steps[:, 60] == 0).all()


def test_demonstrations_pair_each_observation_with_the_expert_action():
    drawings = load_category(None, "hammer", limit=3)
    references = with_expert_actions(build_references(drawings, PAPER_CATEGORIES), drawings, 40)
    samples = expert_samples(references, 40)
    assert samples.batch_size == torch.Size([3 * 40])
    assert torch.equal(samples["action"], references[EXPERT_KEY].reshape(-1))
    assert torch.equal(samples["step_count"].reshape(3, 40), torch.arange(40).expand(3, 40))
    assert torch.equal(samples["reference"].reshape(3, 40, -1)[:, 0], references["reference"])
    first = samples.reshape(3, 40)[:, 0]
    assert not first["canvas"].any() and torch.equal(first["pen"], references["start"])

