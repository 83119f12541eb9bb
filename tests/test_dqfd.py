"""DAgger, the DQfD loss, n-step targets, time features and the stroke-counted target schedule."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential

from torchrl_sketch import canvas
from torchrl_sketch.config import compose_config
from torchrl_sketch.data import PAPER_CATEGORIES, build_references, drawing_to_canvas, load_category
from torchrl_sketch.envs import SketchEnv
from torchrl_sketch.models import QNetwork, SketchQNetwork, make_qvalue_actor
from torchrl_sketch.models.qnet import OBSERVATION_KEYS
from torchrl_sketch.runs import load_checkpoint
from torchrl_sketch.training.dagger import AggregatedDataset, dagger_rollout
from torchrl_sketch.training.dqfd import (
    DQfDLoss,
    StateValue,
    calibrate_value_offset,
    episode_returns,
    fit_state_value,
    large_margin_loss,
    large_margin_terms,
    monte_carlo_returns,
)
from torchrl_sketch.training.dqn import (
    RESTART_KEYS,
    FailedStates,
    FinishedEpisodes,
    GuidedStart,
    load_replay_state,
    make_replay_buffer,
    replay_state,
    run_dqn,
)
from torchrl_sketch.training.expert import EXPERT_IN_KEYS, build_expert, expert_policy

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def sketches():
    drawings = [d for c in ("triangle", "hammer", "sun") for d in load_category(None, c, limit=3)]
    references = build_references(drawings, PAPER_CATEGORIES)
    return references, build_expert(references, [drawing_to_canvas(d) for d in drawings], 30, min_gain=2)


def test_dagger_labels_the_learners_own_states_with_the_expert_action(sketches, tmp_path):
    references, expert = sketches
    torch.manual_seed(0)
    learner = SketchQNetwork(QNetwork(time_features=True, total_strokes=30, pixel_strokes=30))
    indices = torch.tensor([0, 4, 8])
    samples, figures = dagger_rollout(learner, expert, references, indices, 30, 0.0, torch.Generator().manual_seed(0),
                                      avoid_revisits=False)
    assert figures["dagger/learner_share"] == 1.0
    episodes = samples.reshape(3, 30)
    assert torch.equal(episodes["reference_id"][:, 0, 0], indices)

    # The states are the learner's: replaying its greedy choices from blank reproduces every canvas.
    env = SketchEnv(references, 3, pixel_strokes=30, total_strokes=30)
    td = env.reset(TensorDict(reference_index=indices, batch_size=[3]))
    with torch.no_grad():
        for step in range(30):
            assert torch.equal(td["canvas"], episodes["canvas"][:, step])
            td = env.step(td.set("action", learner(*(td[key] for key in OBSERVATION_KEYS)).argmax(-1)))["next"]
    # ... and every label is the expert's action in that state.
    observed = episodes.reshape(-1)
    observed["reference"] = references["reference"][observed["reference_id"].squeeze(-1)]
    assert torch.equal(observed["action"], expert(*(observed[key] for key in EXPERT_IN_KEYS)))

    dataset = AggregatedDataset(tmp_path, cap=120)
    dataset.add(samples, 0)
    more, _ = dagger_rollout(learner, expert, references, torch.tensor([1, 2]), 30, 0.5, torch.Generator().manual_seed(1),
                             avoid_revisits=False)
    dataset.add(more, 1)
    assert len(dataset) == 120 and dataset.iterations == 2, "the aggregated set grows and keeps the newest"
    assert torch.equal(dataset.samples["canvas"][-60:], more["canvas"])
    restored = AggregatedDataset(tmp_path, cap=120)
    restored.restore(2)
    assert torch.equal(restored.samples["action"], dataset.samples["action"])


def test_dagger_rollouts_follow_the_revisit_mask_when_the_agent_does(sketches):
    """With ``avoid_revisits`` the learner's moves are the masked argmax the shipped agent takes, so
    DAgger labels the states that agent meets; this network's plain argmax would stay where it is."""
    references, expert = sketches
    torch.manual_seed(0)
    learner = SketchQNetwork(QNetwork(time_features=True, total_strokes=30, pixel_strokes=30))
    with torch.no_grad():  # a learner that prefers the pen-up move that stays put: a revisit at every step
        learner.qnet.output_network[-1].bias[canvas.encode_action(0, 0, 0)] += 100.0
    indices = torch.tensor([0, 4, 8])
    samples, _ = dagger_rollout(learner, expert, references, indices, 30, 0.0, torch.Generator().manual_seed(0),
                                avoid_revisits=True)
    episodes = samples.reshape(3, 30)
    env = SketchEnv(references, 3, pixel_strokes=30, total_strokes=30)
    td = env.reset(TensorDict(reference_index=indices, batch_size=[3]))
    masked_away = 0
    with torch.no_grad():
        for step in range(30):
            assert torch.equal(td["canvas"], episodes["canvas"][:, step]) and torch.equal(td["pen"], episodes["pen"][:, step])
            values = learner(*(td[key] for key in OBSERVATION_KEYS))
            chosen = values.masked_fill(~td["action_mask"], float("-inf")).argmax(-1)
            masked_away += int((chosen != values.argmax(-1)).sum())
            td = env.step(td.set("action", chosen))["next"]
    assert masked_away > 0, "the mask changed some of the learner's moves"


def test_time_features_make_the_step_count_an_input(sketches):
    references, _ = sketches
    env = SketchEnv(references, 2, pixel_strokes=30, total_strokes=30)
    td = env.reset()
    later = td.clone()
    later["step_count"] = torch.full_like(td["step_count"], 25)
    for time_features, differs in ((True, True), (False, False)):
        torch.manual_seed(0)
        actor = make_qvalue_actor(QNetwork(time_features=time_features, total_strokes=30, pixel_strokes=20))
        values = actor(td.clone())["action_value"], actor(later.clone())["action_value"]
        assert (not torch.equal(*values)) == differs


def test_margin_loss_and_n_step_target_match_a_hand_computation(sketches):
    references, _ = sketches
    torch.manual_seed(0)
    env = SketchEnv(references, 4, pixel_strokes=30, total_strokes=30, seed=0)
    actor = make_qvalue_actor()
    gamma, n_steps, margin = 0.9, 3, 0.8
    loss_module = DQfDLoss(actor, gamma=gamma, n_steps=n_steps, margin=margin, loss_function="l2",
                           action_space=env.action_spec, td_weight=1.0)
    with torch.no_grad():
        loss_module.target_value_network_params.apply(lambda p: p.add_(0.05 * torch.randn_like(p)))

    td = env.reset()
    td["action"] = torch.tensor([3, 130, 200, 60])
    td = env.step(td)
    td["next", "reward"] = torch.tensor([[1.0], [-0.5], [0.25], [2.0]])  # an n-step discounted sum
    td["next", "terminated"] = td["next", "done"] = torch.tensor([[False], [True], [False], [False]])
    td["expert_action"] = torch.tensor([3, 7, 150, 241])
    # Two demonstrations (weight 0.5), an agent transition whose margin is annealed away (0) and one
    # without an expert label (-1, weight 0): DQfD's margin lands on the demonstrations only.
    weights = torch.tensor([0.5, 0.0, 0.5, 0.0])
    td["margin_weight"] = weights

    with torch.no_grad():
        q = actor(td.clone())["action_value"]
        q_online_next = actor(td["next"].clone())["action_value"]
        with loss_module.target_value_network_params.to_module(actor):
            q_target_next = actor(td["next"].clone())["action_value"]
    chosen = q.gather(-1, td["action"][:, None]).squeeze(-1)
    bootstrap = q_target_next.gather(-1, q_online_next.argmax(-1, keepdim=True)).squeeze(-1)
    target = td["next", "reward"].squeeze(-1) + gamma**n_steps * (~td["next", "terminated"].squeeze(-1)) * bootstrap
    td_loss = (chosen - target).square().mean()
    margins = torch.tensor([
        max(float(q[i, a]) + (0.0 if a == int(td["expert_action"][i]) else margin) for a in range(canvas.NUM_ACTIONS))
        - float(q[i, td["expert_action"][i]])
        for i in range(4)
    ])
    weighted = (weights * margins).mean()
    assert margins[1] > 0, "the unweighted sample would have paid a margin"
    out = loss_module(td)
    assert out["loss_td"].item() == pytest.approx(td_loss.item(), rel=1e-4)
    assert out["loss_margin"].item() == pytest.approx(weighted.item(), rel=1e-4)
    assert out["loss"].item() == pytest.approx(td_loss.item() + weighted.item(), rel=1e-4)
    loss_module.td_weight = 0.25  # dqn.td_weight scales the TD term only; loss_td is reported unweighted
    scaled = loss_module(td)
    assert scaled["loss_td"].item() == pytest.approx(td_loss.item(), rel=1e-4)
    assert scaled["loss"].item() == pytest.approx(0.25 * td_loss.item() + weighted.item(), rel=1e-4)
    loss_module.td_weight = 1.0

    # Zero weight on every non-demonstration sample: their Q-values get no margin gradient at all.
    td["expert_action"] = torch.tensor([3, -1, 150, -1])
    q_grad = torch.zeros(4, canvas.NUM_ACTIONS, requires_grad=True)
    terms = large_margin_terms(q_grad + q, td["expert_action"], margin)
    assert terms[1].item() == 0.0 and terms[3].item() == 0.0, "no label, no margin term"
    (weights * terms).mean().backward()
    assert q_grad.grad[[1, 3]].abs().sum().item() == 0.0 and q_grad.grad[[0, 2]].abs().sum().item() > 0
    # Prioritized replay: each sample's |TD error| goes back as its priority, its importance weight scales its TD term.
    assert torch.allclose(td["td_error"], (chosen - target).abs(), rtol=1e-4)
    importance = torch.tensor([1.0, 0.25, 0.5, 0.0])
    weighted_td = loss_module(td.clone().set("priority_weight", importance))["loss_td"]
    assert weighted_td.item() == pytest.approx((importance * (chosen - target).square()).mean().item(), rel=1e-4)
    without = loss_module(td.exclude("margin_weight"))
    assert "loss_margin" not in without.keys() and without["loss"].item() == pytest.approx(td_loss.item(), rel=1e-4)
    leading = torch.zeros(1, 5)
    leading[0, 2] = margin
    assert large_margin_loss(leading, torch.tensor([2]), margin).item() == 0.0, "a lead of the margin costs nothing"


def test_munchausen_target_matches_a_hand_computation(sketches):
    """The target network's ``tau * log pi`` of the taken move, clipped, is added to the reward and the next
    state's soft value over its allowed moves replaces the argmax; alpha 0 with a tiny tau is Double DQN's
    target again while the two networks agree on the argmax."""
    references, _ = sketches
    torch.manual_seed(0)
    env = SketchEnv(references, 4, pixel_strokes=30, total_strokes=30, seed=0)
    actor = make_qvalue_actor()
    gamma, (alpha, tau, clip) = 0.9, (0.9, 0.5, -5.0)
    loss_module = DQfDLoss(actor, gamma=gamma, n_steps=1, margin=0.8, loss_function="l2", action_space=env.action_spec,
                           td_weight=1.0, mask_next_actions=True, munchausen=(alpha, tau, clip))
    with torch.no_grad():
        loss_module.target_value_network_params.apply(lambda p: p.add_(0.05 * torch.randn_like(p)))
    td = env.reset()
    td["action"] = torch.tensor([3, 130, 200, 60])
    td = env.step(td)
    td["next", "terminated"] = td["next", "done"] = torch.tensor([[False], [True], [False], [False]])
    td["action_mask"][0, 5] = False  # one ruled-out move of the first state and a whole column of the next
    td["next", "action_mask"][:, 7] = False

    with torch.no_grad():
        q = actor(td.clone())["action_value"].gather(-1, td["action"][:, None]).squeeze(-1)
        with loss_module.target_value_network_params.to_module(actor):
            q_target = actor(td.clone())["action_value"].double()
            q_target_next = actor(td["next"].clone())["action_value"].double()
    bonus, soft = [], []
    for i in range(4):
        allowed = td["action_mask"][i].nonzero().flatten()
        logits = q_target[i, allowed] / tau
        log_pi = logits - torch.logsumexp(logits, 0)
        taken = (allowed == td["action"][i]).nonzero().flatten()  # move 60 of the last state is ruled out
        bonus.append(alpha * (min(max(tau * float(log_pi[taken]), clip), 0.0) if len(taken) else clip))
        allowed = td["next", "action_mask"][i].nonzero().flatten()
        logits = q_target_next[i, allowed] / tau
        pi = torch.softmax(logits, 0)
        soft.append(float((pi * (q_target_next[i, allowed] - tau * torch.log_softmax(logits, 0))).sum()))
    alive = (~td["next", "terminated"].squeeze(-1)).double()
    target = td["next", "reward"].squeeze(-1).double() + torch.tensor(bonus) + gamma * alive * torch.tensor(soft)
    assert bonus[3] == alpha * clip and alpha * clip < min(bonus[:3]) < 0, "a trailing move pays, a ruled-out one the clip"
    out = loss_module(td)
    assert out["loss_td"].item() == pytest.approx((q.double() - target).square().mean().item(), rel=1e-4)
    assert out["munchausen_bonus"].item() == pytest.approx(sum(bonus) / 4, rel=1e-4)

    # Fresh losses, so that the target network is the online one: the soft value's max is Double DQN's bootstrap.
    options = dict(gamma=gamma, n_steps=1, margin=0.8, loss_function="l2", action_space=env.action_spec, td_weight=1.0,
                   mask_next_actions=True)
    vanishing = DQfDLoss(actor, **options, munchausen=(0.0, 1e-4, clip))
    assert vanishing(td)["loss_td"].item() == pytest.approx(DQfDLoss(actor, **options)(td)["loss_td"].item(), rel=1e-4)


def test_self_imitation_lifts_q_to_the_return_and_never_lowers_it(sketches):
    """``"return_bound"``: rows whose return lies above Q(s, a) pay ``weight * (G - Q)^2`` (l2) and get a
    gradient that raises Q; rows below it, or with weight 0, pay nothing and get no gradient from it."""
    references, _ = sketches
    torch.manual_seed(0)
    env = SketchEnv(references, 4, pixel_strokes=30, total_strokes=30, seed=0)
    actor = make_qvalue_actor()
    loss_module = DQfDLoss(actor, gamma=0.9, n_steps=1, margin=0.8, loss_function="l2", action_space=env.action_spec,
                           td_weight=1.0)
    td = env.reset()
    td["action"] = torch.tensor([3, 130, 200, 60])
    td = env.step(td)
    with torch.no_grad():
        chosen = actor(td.clone())["action_value"].gather(-1, td["action"][:, None]).squeeze(-1)
    td["return_bound"] = chosen + torch.tensor([0.5, -0.5, 0.25, 1.0])  # above, below, above, above (weight 0)
    weights = torch.tensor([2.0, 2.0, 2.0, 0.0])
    td["return_bound_weight"] = weights
    expected = (weights * torch.tensor([0.5, 0.0, 0.25, 1.0]).square()).mean()
    out = loss_module(td)
    assert out["loss_self_imitation"].item() == pytest.approx(expected.item(), rel=1e-3)
    assert out["self_imitation_active"].item() == pytest.approx(2 / 3)
    assert out["loss"].item() == pytest.approx(out["loss_td"].item() + expected.item(), rel=1e-3)
    plain = loss_module(td.exclude("return_bound", "return_bound_weight"))
    assert "loss_self_imitation" not in plain.keys() and plain["loss"].item() == pytest.approx(out["loss_td"].item(), rel=1e-4)

    # The term's gradient raises Q(s, a) of the two rows below their return: one SGD step on it alone.
    loss_module.td_weight = 0.0
    parameters = [p for p in loss_module.parameters() if p.requires_grad]
    loss_module(td)["loss"].backward()
    with torch.no_grad():
        for p in parameters:
            p.sub_(1e-3 * p.grad)
        after = actor(td.clone())["action_value"].gather(-1, td["action"][:, None]).squeeze(-1)
    assert (after[[0, 2]] > chosen[[0, 2]]).all()


def test_the_guide_makes_the_first_moves_of_each_episode_then_hands_over(sketches):
    """``GuidedStart``: in every episode the expert's moves up to a switch step drawn in 0..horizon, the
    agent's from there on; a new horizon applies from the next episode's start."""
    references, expert = sketches
    env = SketchEnv(references, 6, pixel_strokes=8, total_strokes=8, seed=0)
    agent_action = 117  # the agent: one fixed move
    agent = TensorDictModule(lambda step: torch.full_like(step, agent_action).squeeze(-1), in_keys=["step_count"],
                             out_keys=["action"])
    guide = GuidedStart(expert, horizon=5, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        steps = env.rollout(16, TensorDictSequential(agent, guide), break_when_any_done=False)  # [6, 16]
        guide.horizon = 0
        after = env.rollout(8, TensorDictSequential(agent, guide), break_when_any_done=False)
        labels = expert(*(steps[key] for key in EXPERT_IN_KEYS)).reshape(steps.shape)
    for episode in (slice(0, 8), slice(8, 16)):
        actions, expert_actions = steps["action"][:, episode], labels[:, episode]
        guided = actions != agent_action
        switch = guided.sum(1)  # expert moves come first, then the agent's alone
        assert torch.equal(guided, torch.arange(8) < switch[:, None])
        assert torch.equal(actions[guided], expert_actions[guided]) and int(switch.max()) <= 5
    assert steps["action"].ne(agent_action).sum(1).gt(0).all(), "every env was guided for some moves"
    assert after["action"].eq(agent_action).all(), "horizon 0: the agent alone"


def test_restarts_resume_the_agents_failed_episodes_exactly_where_they_were(sketches):
    """``FailedStates`` pools states of episodes that end with ink left, only those right after an inking
    move, ``per_episode`` of each; a reset restarted from one of them continues as the original did."""
    references, _ = sketches
    env = SketchEnv(references, 9, pixel_strokes=12, total_strokes=12, seed=0)
    moves = torch.Generator().manual_seed(1)
    random_moves = TensorDictModule(lambda mask: torch.multinomial(mask.float(), 1, generator=moves).squeeze(-1),
                                    in_keys=["action_mask"], out_keys=["action"])
    with torch.no_grad():
        episodes = env.rollout(12, random_moves, break_when_any_done=False)  # 12 random moves draw too little
    # Env 0's drawing as finished: its last canvas is its reference, so none of its states may be pooled.
    episodes["next", "canvas"][0, -1] = episodes["next", "reference"][0, -1]
    failed_states = FailedStates(share=0.5, per_episode=3, capacity=100, num_envs=9, canvas_size=env.canvas_size,
                                 generator=torch.Generator().manual_seed(0))
    failed_states.add(episodes[:, :5])  # batches cut mid-episode, as the collector's
    assert len(failed_states.pool) == 0, "nothing pooled before an episode ends"
    failed_states.add(episodes[:, 5:])
    inked = (episodes["next", "canvas"] != episodes["canvas"]).any(-1) & ~episodes["next", "done"].squeeze(-1)
    assert inked[0].any() and len(failed_states.pool) == int(inked[1:].sum(1).clamp(max=3).sum()) > 0
    # The reset hook: about `share` of the resetting envs restart, never one that is not resetting.
    resetting = torch.arange(9) % 3 != 0
    drawn = [failed_states(resetting) for _ in range(200)]
    restarted = torch.stack([where for where, _ in filter(None, drawn)])
    assert not restarted[:, ~resetting].any() and 0.4 < restarted.float().sum() / (200 * 6) < 0.6
    assert all(len(states) == int(where.sum()) for where, states in filter(None, drawn))
    pooled = failed_states.pool[:]
    observed = {(int(e), int(t)) for e, t in inked.nonzero() if e > 0}
    for row in pooled:
        matches = [(e, t) for e, t in observed if torch.equal(episodes["next", "canvas"][e, t], row["canvas"])
                   and int(episodes["next", "step_count"][e, t]) == int(row["step_count"])]
        assert matches, "every pooled state is an observed post-inking state"

    # Restart every env from the state after move 4 of an inking episode; compare with the original from there.
    e, t = min(observed, key=lambda et: abs(et[1] - 4))
    state = episodes["next"][e, t].select(*RESTART_KEYS)
    fresh = SketchEnv(references, 2, pixel_strokes=12, total_strokes=12, seed=5)
    fresh.restarts = lambda reset: (torch.tensor([False, True]), state.unsqueeze(0))
    start = fresh.reset()
    for key in ("canvas", "pen", "pen_down", "step_count", "similarity", "action_mask", "reference_id"):
        assert torch.equal(start[key][1], episodes["next", key][e, t]), key
    replay = episodes["action"][e, t + 1:]
    for step, action in enumerate(replay):
        out = fresh.step(start.set("action", torch.stack([action, action])))["next"]
        assert torch.equal(out["canvas"][1], episodes["next", "canvas"][e, t + 1 + step])
        assert torch.isclose(out["reward"][1], episodes["next", "reward"][e, t + 1 + step]).all()
        start = out
    assert bool(out["done"][1]) and int(out["step_count"][1]) == 12, "the restarted episode ends on the original's step"
    with pytest.raises(ValueError, match=r"restored step_count values must lie in \[0, 12\), got \[12, 12\]"):
        fresh.restore(torch.tensor([True, False]), episodes["next"][e, -1:].select(*RESTART_KEYS))
    chosen = fresh.reset(TensorDict(reference_index=torch.tensor([3, 4]), batch_size=[2]))
    assert chosen["step_count"].eq(0).all() and chosen["reference_id"].flatten().tolist() == [3, 4], \
        "references chosen by the caller are drawn from blank, not restarted"


def test_finished_episodes_carry_their_discounted_return(sketches):
    """Collector batches cut where the episodes end: those steps come out with ``G_t = r_t + gamma G_{t+1}``
    within their episode, the steps after wait for theirs, and episodes that do not end together are refused."""
    references, _ = sketches
    env = SketchEnv(references, 2, pixel_strokes=4, total_strokes=4, seed=0)
    torch.manual_seed(0)
    with torch.no_grad():
        steps = env.rollout(8, break_when_any_done=False)  # [2, 8]: two episodes of 4 steps
    assert steps["next", "done"].squeeze(-1)[:, 3].all()
    held = FinishedEpisodes(gamma=0.5)
    assert held.add(steps[:, :3]) is None, "no episode has ended yet"
    finished = held.add(steps[:, 3:6])
    rewards = steps["next", "reward"].squeeze(-1)[:, :4]
    by_hand = torch.stack([rewards[:, t:].mul(0.5 ** torch.arange(4 - t)).sum(-1) for t in range(4)], dim=1)
    assert finished.shape == (8,) and torch.allclose(finished["return_bound"], by_hand.reshape(-1))
    assert torch.equal(finished["action"], steps["action"][:, :4].reshape(-1))
    second = held.add(steps[:, 6:])
    assert torch.equal(second["action"], steps["action"][:, 4:].reshape(-1)), "the next episode's first steps waited"
    assert torch.allclose(episode_returns(torch.ones(1, 4), torch.tensor([[False, True, False, True]]), 0.5),
                          torch.tensor([[1.5, 1.0, 1.5, 1.0]]))

    uneven = steps[:, :4].clone()
    uneven["next", "done"][1, 3] = False
    with pytest.raises(RuntimeError, match="end together"):
        FinishedEpisodes(gamma=0.5).add(uneven)


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_self_imitation_run_keeps_the_agents_finished_episodes(tmp_path):
    """``dqn.self_imitation.share``: the smoke run's four rounds of finished episodes (4 envs x 16 strokes)
    are in the checkpoint with their returns, the loss logged its self-imitation term, and a resumed run
    goes on from those episodes (two more rounds in 128 more strokes)."""
    overrides = ["+experiment=smoke", "dqn.self_imitation.share=0.25", "dqn.buffer_size=512"]
    cfg = compose_config("train", overrides)
    state = load_checkpoint(run_dqn(cfg, tmp_path, None, compose_path(cfg.stages.classifier)))
    stored = state["self_imitation_buffer"]["_storage"]
    assert stored["_len"] == 256 and stored["_storage"]["return_bound"].shape == (512,)
    assert (tmp_path / "logs/dqn/scalars/train/loss_self_imitation.csv").is_file()
    cfg = compose_config("train", [*overrides, "resume=true", "dqn.max_total_strokes=384"])
    state = load_checkpoint(run_dqn(cfg, tmp_path, None, compose_path(cfg.stages.classifier)))
    assert state["frames"] == 384 and state["self_imitation_buffer"]["_storage"]["_len"] == 384


def _env_and_actor(references, num_envs: int, strokes: int):
    """A seeded env and a fresh Q-network (remaining ink, time features) with its greedy actor."""
    torch.manual_seed(0)
    env = SketchEnv(references, num_envs, pixel_strokes=strokes, total_strokes=strokes, seed=0)
    qnet = QNetwork(remaining_ink=True, time_features=True, total_strokes=strokes, pixel_strokes=strokes)
    return env, qnet, make_qvalue_actor(qnet)


def test_state_value_enters_the_td_error_and_leaves_the_greedy_action_alone(sketches):
    """V(s) is added to the taken action's Q and (its target copy) to the bootstrap; at zero it changes nothing."""
    references, _ = sketches
    env, qnet, actor = _env_and_actor(references, 4, 30)
    gamma = 0.9
    state_value = StateValue(qnet.options, hidden=16)
    plain = DQfDLoss(actor, gamma=gamma, n_steps=1, margin=0.8, loss_function="l2", action_space=env.action_spec,
                     td_weight=1.0)
    with_value = DQfDLoss(actor, gamma=gamma, n_steps=1, margin=0.8, loss_function="l2", action_space=env.action_spec,
                          td_weight=1.0, state_value=state_value)
    td = env.reset()
    td["action"] = torch.tensor([3, 130, 200, 60])
    td = env.step(td)
    td["next", "reward"] = torch.tensor([[1.0], [-0.5], [0.25], [2.0]])
    assert with_value(td)["loss_td"].item() == pytest.approx(plain(td)["loss_td"].item(), rel=1e-6), "V starts at 0"

    with torch.no_grad():
        state_value.head[-1].bias.fill_(2.0)   # online V = 2 everywhere, target V still 0
        q = actor(td.clone())["action_value"]
        q_online_next = actor(td["next"].clone())["action_value"]
        with with_value.target_value_network_params.to_module(actor):
            q_target_next = actor(td["next"].clone())["action_value"]
    chosen = q.gather(-1, td["action"][:, None]).squeeze(-1) + 2.0
    bootstrap = q_target_next.gather(-1, q_online_next.argmax(-1, keepdim=True)).squeeze(-1)
    alive = (~td["next", "terminated"].squeeze(-1)).float()
    target = td["next", "reward"].squeeze(-1) + gamma * alive * bootstrap
    assert with_value(td)["loss_td"].item() == pytest.approx((chosen - target).square().mean().item(), rel=1e-4)
    with_value.sync_state_value()  # now the bootstrap carries V = 2 too
    target = td["next", "reward"].squeeze(-1) + gamma * alive * (bootstrap + 2.0)
    assert with_value(td)["loss_td"].item() == pytest.approx((chosen - target).square().mean().item(), rel=1e-4)
    assert not any(p.requires_grad for p in with_value.target_state_value.parameters())
    # V is no part of the agent: the actor's greedy actions are those of the Q-network alone.
    assert torch.equal(actor(td.clone())["action"], q.argmax(-1))


def test_the_anchor_holds_q_values_to_the_stages_start(sketches):
    """``anchor_weight``: zero while the network is its start; after the network moves, the term is
    ``loss(Q, Q_start)`` over every action by hand, a step on it alone brings Q back toward the start,
    and a resumed loss module holds the same start."""
    references, _ = sketches
    env, qnet, actor = _env_and_actor(references, 4, 30)
    loss_module = DQfDLoss(actor, gamma=0.9, n_steps=1, margin=0.8, loss_function="l2", action_space=env.action_spec,
                           td_weight=0.0, anchor_weight=3.0)
    td = env.reset()
    td["action"] = torch.tensor([3, 130, 200, 60])
    td = env.step(td)
    loss_module.set_anchor()
    assert loss_module(td)["loss_anchor"].item() == 0.0
    with torch.no_grad():
        start = actor(td.clone())["action_value"]
        qnet.output_network[-1].bias.add_(torch.linspace(-1.0, 1.0, start.shape[-1]))
        moved = actor(td.clone())["action_value"]
    out = loss_module(td)
    assert out["loss_anchor"].item() == pytest.approx((moved - start).square().mean().item(), rel=1e-4)
    assert out["loss"].item() == pytest.approx(3.0 * out["loss_anchor"].item(), rel=1e-4)
    resumed = DQfDLoss(actor, gamma=0.9, n_steps=1, margin=0.8, loss_function="l2", action_space=env.action_spec,
                       td_weight=0.0, anchor_weight=3.0)
    resumed.load_state_dict(loss_module.state_dict())
    assert resumed(td)["loss_anchor"].item() == pytest.approx(out["loss_anchor"].item(), rel=1e-6)
    out["loss"].backward()
    with torch.no_grad():
        for p in loss_module.parameters():
            if p.grad is not None:
                p.sub_(1e-2 * p.grad)
        after = actor(td.clone())["action_value"]
    assert (after - start).square().mean() < (moved - start).square().mean()


def test_fitting_the_state_value_brings_v_plus_q_to_the_returns(sketches):
    references, _ = sketches
    env, qnet, actor = _env_and_actor(references, 8, 20)
    episodes = env.rollout(20, actor, auto_reset=False, tensordict=env.reset())
    returns = monte_carlo_returns(episodes["next", "reward"].squeeze(-1), 0.9).reshape(-1)
    state_value = StateValue(qnet.options, hidden=32)
    before = {name: p.clone() for name, p in qnet.named_parameters()}
    fit = fit_state_value(state_value, actor, episodes.reshape(-1), returns, steps=200, batch_size=32, lr=3e-3,
                          generator=torch.Generator().manual_seed(0))
    assert fit["state_value/rms_after"] < 0.5 * fit["state_value/rms_before"]
    assert all(torch.equal(p, before[name]) for name, p in qnet.named_parameters()), "the Q-network is left alone"


def test_monte_carlo_returns_discount_to_the_episode_end():
    returns = monte_carlo_returns(torch.tensor([[1.0, 0.0, 2.0]]), 0.5)
    assert torch.allclose(returns, torch.tensor([[1.5, 1.0, 2.0]]))


@pytest.mark.parametrize("target_update", [64, 96])
@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_target_network_syncs_every_target_update_strokes(tmp_path, target_update):
    cfg = compose_config("train", ["+experiment=smoke", f"dqn.target_update={target_update}", "logger.backend=null"])
    path = run_dqn(cfg, tmp_path, None, compose_path(cfg.stages.classifier))
    state = load_checkpoint(path)
    assert state["frames"] == 256 and state["updates"] == 256 // 32 * 4
    assert state["syncs"] == 256 // target_update
    online = {key: value for key, value in state["loss"].items() if key.startswith("value_network_params")}
    target = {key.replace("target_", "", 1): value for key, value in state["loss"].items()
              if key.startswith("target_value_network_params")}
    in_sync = all(torch.equal(online[key], target[key]) for key in online)
    assert in_sync == (256 % target_update == 0), "a sync lands on the last batch only when 256 is a multiple"


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_prioritized_replay_learns_priorities_that_survive_a_weights_only_checkpoint(tmp_path):
    """``dqn.prioritized.enabled``: TD errors replace the first-seen priority, and a resumed run draws
    from the same priorities (the checkpoint keeps the sampler's trees as tensors)."""
    cfg = compose_config("train", ["+experiment=smoke", "dqn.prioritized.enabled=true", "logger.backend=null"])
    state = load_checkpoint(run_dqn(cfg, tmp_path, None, compose_path(cfg.stages.classifier)))  # weights_only
    leaves = state["buffer"]["_sampler"]["_sum_tree"][: cfg.dqn.buffer_size]
    assert isinstance(leaves, torch.Tensor) and leaves.unique().numel() > 10, "priorities follow the TD errors"
    assert state["updates"] == 256 // 32 * 4

    buffer = make_replay_buffer(cfg, int(cfg.dqn.buffer_size), torch.device("cpu"), prioritized=True)
    load_replay_state(buffer, state["buffer"])
    assert torch.equal(replay_state(buffer)["_sampler"]["_sum_tree"], state["buffer"]["_sampler"]["_sum_tree"])
    torch.manual_seed(0)
    sample = buffer.sample(4096)
    flat_index = sample["index"][:, 0] * cfg.collector.num_envs + sample["index"][:, 1]  # storage [rows, envs]
    drawn = torch.bincount(flat_index, minlength=cfg.dqn.buffer_size).float()
    expected = leaves / leaves.sum() * 4096
    busiest = expected.argmax()
    assert drawn[busiest] > 2 * expected.mean(), "the highest priority is drawn far more often than the average"
    assert (sample["priority_weight"] <= 1).all() and sample["priority_weight"].min() < 1


def compose_path(value):
    from torchrl_sketch.train import resolve_checkpoint

    return resolve_checkpoint(value)


@pytest.mark.parametrize("source", ["expert", "agent"])
def test_calibration_moves_q_values_to_the_returns_and_keeps_every_ranking(sketches, source):
    """``dqn.calibration.source``: Q of the action taken (the expert's on its demonstrations, or the greedy
    agent's on its own episodes) is fitted to the return that followed, by one offset per state."""
    references, expert = sketches
    torch.manual_seed(0)
    actor = make_qvalue_actor(QNetwork(time_features=True, total_strokes=30, pixel_strokes=30))
    env = SketchEnv(references, 9, pixel_strokes=30, total_strokes=30)
    with torch.no_grad():
        episodes = env.rollout(30, expert_policy(expert) if source == "expert" else actor, auto_reset=False,
                               tensordict=env.reset(TensorDict(reference_index=torch.arange(9), batch_size=[9])))
    samples = episodes.reshape(-1)
    returns = monte_carlo_returns(episodes["next", "reward"].squeeze(-1), 0.9).reshape(-1)
    before = actor(samples.clone())["action_value"]
    fit = calibrate_value_offset(actor.module[0].module, samples, returns, ridge=1e-3)
    after = actor(samples.clone())["action_value"]
    assert fit["calibration/rms_after"] < 0.5 * fit["calibration/rms_before"]
    shift = after - before
    assert torch.allclose(shift, shift[:, :1].expand_as(shift), atol=1e-4), "one offset per state, for every action"
    top = before.topk(2, dim=-1).values
    clear = top[:, 0] - top[:, 1] > 1e-3  # an untrained network has near-ties that float rounding may swap
    assert clear.any() and torch.equal(after.argmax(-1)[clear], before.argmax(-1)[clear]), "the greedy policy is unchanged"
    taken_q = after.gather(-1, samples["action"][:, None]).squeeze(-1)
    assert (taken_q - returns).square().mean().sqrt().item() == pytest.approx(fit["calibration/rms_after"], rel=1e-3)
