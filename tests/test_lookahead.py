"""The agent improved by its own rollouts (training/lookahead.py) and the env copies it plays them in."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_sketch.config import compose_config
from torchrl_sketch.data import PAPER_CATEGORIES, build_references, load_category
from torchrl_sketch.envs import SketchEnv, run_episodes
from torchrl_sketch.evaluation import advantage_transfer, label_fit, lookahead, shift_consistency
from torchrl_sketch.models import QNetwork, make_qvalue_actor
from torchrl_sketch.runs import load_checkpoint
from torchrl_sketch.train import resolve_checkpoint
from torchrl_sketch.training.dqn import (
    DEMONSTRATIONS,
    margin_labels,
    run_dqn,
    uses_expert,
)
from torchrl_sketch.training.lookahead import RolloutLookahead, lookahead_policy

torch.set_num_threads(1)
STROKES = 20


@pytest.fixture(scope="module")
def references():
    drawings = [d for c in ("triangle", "hammer", "sun") for d in load_category(None, c, limit=3)]
    return build_references(drawings, PAPER_CATEGORIES)


def _greedy_actor():
    """A fresh Q-network's greedy actor that follows the revisit mask: a poor but deterministic policy."""
    torch.manual_seed(0)
    qnet = QNetwork(remaining_ink=True, time_features=True, total_strokes=STROKES, pixel_strokes=STROKES)
    return make_qvalue_actor(qnet, avoid_revisits=True).eval()


def _started(references):
    """An env of one environment per reference, reset to the references' starts, and its first observation."""
    env = SketchEnv(references, len(references), pixel_strokes=STROKES, total_strokes=STROKES, seed=0)
    return env, env.reset(TensorDict(reference_index=torch.arange(len(references)), batch_size=[len(references)]))


def _branches_for(references):
    """The lookahead's factory of branch environments over ``references``."""
    return lambda size: SketchEnv(references, size, pixel_strokes=STROKES, total_strokes=STROKES)


def _episode(references, policy_for):
    """One episode per reference of ``policy_for(env)``, from the references' starts."""
    env, start = _started(references)
    policy = policy_for(env)
    with torch.no_grad():
        return env.rollout(STROKES, policy, auto_reset=False, tensordict=start), policy


def test_copied_episodes_continue_exactly_as_their_originals(references):
    """After random moves, each copy of an episode (revisit mask included) gives the original's
    observations and rewards under the same moves; a copy of the wrong size is refused."""
    original = SketchEnv(references, 9, pixel_strokes=STROKES, total_strokes=STROKES, seed=0)
    copies = SketchEnv(references, 18, pixel_strokes=STROKES, total_strokes=STROKES, seed=1)
    original.reset(), copies.reset()
    moves = torch.Generator().manual_seed(0)

    def random_moves(env):
        return torch.multinomial(env.action_mask().float(), 1, generator=moves).squeeze(1)

    for _ in range(8):
        original.advance(random_moves(original))
    copies.copy_episodes(original, 2)
    for _ in range(8):
        action = random_moves(original)
        reward, _ = original.advance(action)
        copied_reward, _ = copies.advance(action.repeat_interleave(2))
        assert torch.equal(copied_reward, reward.repeat_interleave(2, 0))
        seen, copied = original.observe(), copies.observe()
        for key in ("canvas", "pen", "step_count", "similarity", "action_mask", "reference_id"):
            assert torch.equal(copied[key], seen[key].repeat_interleave(2, 0)), key
    with pytest.raises(ValueError, match="copy_episodes needs 3 x 9 environments"):
        copies.copy_episodes(original, 3)


def test_lookahead_with_one_candidate_is_the_greedy_agent(references):
    actor = _greedy_actor()
    greedy, _ = _episode(references, lambda env: actor)
    lookahead, policy = _episode(references, lambda env: RolloutLookahead(actor, env, _branches_for(references), 1))
    assert torch.equal(lookahead["action"], greedy["action"]) and policy.changed_moves == 0


def test_lookahead_returns_are_exact_and_never_worse_than_the_agents(references):
    """The agent's own candidate scores what the agent's episode scores from the same state, and the
    continuation kept after a move is the agent's own from the next state; the improved policy's episode
    returns at least the agent's on every reference (policy improvement), and more on some."""
    actor = _greedy_actor()
    greedy, _ = _episode(references, lambda env: actor)
    greedy_return = greedy["next", "reward"].squeeze(-1).sum(1)

    def improved(env):
        return RolloutLookahead(actor, env, _branches_for(references), 3)

    env, start = _started(references)
    policy = improved(env)
    with torch.no_grad():
        values = actor(start.clone())["action_value"].masked_fill(~start["action_mask"], -float("inf"))
        returns = policy.rollouts(values.topk(3, dim=1).indices)[0].sum(2)
    assert torch.allclose(returns[:, 0], greedy_return, atol=1e-4)
    assert torch.equal(env.observe()["canvas"], start["canvas"]), "the episode itself is left where it was"
    # The rollout of the move made is kept as the agent's continuation from the next state: exactly
    # what a fresh rollout of the agent from there gives, so the next move need not play it again.
    with torch.no_grad():
        env.advance(policy(start.clone())["action"])
        kept_rewards, kept_actions = policy.continuation
        after = env.observe()
        fresh_rewards, fresh_actions = policy.rollouts(actor(after)["action"][:, None])
    assert torch.equal(kept_actions, fresh_actions) and torch.equal(kept_rewards, fresh_rewards)
    lookahead, policy = _episode(references, improved)
    lookahead_return = lookahead["next", "reward"].squeeze(-1).sum(1)
    assert (lookahead_return >= greedy_return - 1e-4).all()
    assert (lookahead_return > greedy_return + 1e-3).any() and policy.changed_moves > 0


def test_a_planning_agent_draws_at_least_as_close_as_the_greedy_one(references):
    """``lookahead_policy``: the actor itself with one candidate; with two, its candidates are played out
    in copies rewarded by the similarity gain at every move, even where the episode's last moves are the
    classifier's, so that (without a step penalty) every drawing ends at least as similar as the greedy
    agent's, and some more."""
    actor = _greedy_actor()
    env = SketchEnv(references, len(references), pixel_strokes=STROKES // 2, total_strokes=STROKES, step_penalty=0.0,
                    theta=lambda canvas, category: torch.zeros(len(category)), seed=0)
    assert lookahead_policy(actor, env, 1) is actor
    with pytest.raises(ValueError, match="lookahead candidates must be >= 1"):
        lookahead_policy(actor, env, 0)
    planner = lookahead_policy(actor, env, 2)
    branches = planner.branches_for(2 * len(references))
    assert branches.pixel_strokes == branches.total_strokes == STROKES and branches.step_penalty == 0.0
    greedy, planned = run_episodes(env, actor), run_episodes(env, planner)
    assert (planned.similarity >= greedy.similarity - 1e-6).all()
    assert (planned.similarity > greedy.similarity + 1e-4).any() and planner.changed_moves > 0


def test_the_gains_of_the_moves_sum_to_the_improvement_of_the_episode(references):
    """Each move records the agent's own choice and the return the move made gains over it: zero where
    they agree, positive where the rollouts changed the move, and over an episode the gains add up to
    its return minus the greedy agent's (the performance-difference identity)."""
    actor = _greedy_actor()
    greedy, _ = _episode(references, lambda env: actor)
    lookahead, policy = _episode(references, lambda env: RolloutLookahead(actor, env, _branches_for(references), 3))
    gains, changed = lookahead["lookahead_gain"], lookahead["action"] != lookahead["agent_action"]
    assert int(changed.sum()) == policy.changed_moves > 0
    assert (gains[~changed] == 0).all() and (gains[changed] > 0).all()
    improvement = lookahead["next", "reward"].squeeze(-1).sum(1) - greedy["next", "reward"].squeeze(-1).sum(1)
    assert torch.allclose(gains.sum(1), improvement, atol=1e-3)
    with torch.no_grad():
        own = actor(lookahead.select(*actor.in_keys).reshape(-1).clone())["action"].reshape(lookahead.shape)
    assert torch.equal(own, lookahead["agent_action"]), "the agent's own choice in the states the episode visited"


def test_planning_the_first_moves_keeps_exactly_their_gains(references):
    """``moves=N`` improves each episode's first N moves and then lets the agent play on: its episodes are
    the fully planned ones up to move N, so their return is the greedy one plus the gains the full
    planner made at those N moves, and every later move is the agent's own greedy choice."""
    actor = _greedy_actor()
    greedy, _ = _episode(references, lambda env: actor)
    full, _ = _episode(references, lambda env: RolloutLookahead(actor, env, _branches_for(references), 3))
    first, policy = _episode(references, lambda env: RolloutLookahead(actor, env, _branches_for(references), 3, moves=4))
    assert torch.equal(first["action"][:, :4], full["action"][:, :4])
    assert (first["lookahead_gain"][:, 4:] == 0).all() and torch.equal(first["action"][:, 4:], first["agent_action"][:, 4:])
    greedy_return = greedy["next", "reward"].squeeze(-1).sum(1)
    expected = greedy_return + full["lookahead_gain"][:, :4].sum(1)
    assert torch.allclose(first["next", "reward"].squeeze(-1).sum(1), expected, atol=1e-3)
    assert 0 < policy.changed_moves < int((full["action"] != full["agent_action"]).sum())
    with pytest.raises(ValueError, match="moves must be >= 1"):
        RolloutLookahead(actor, None, _branches_for(references), 3, moves=0)


@pytest.mark.usefixtures("quickdraw_root")
def test_double_dqn_learns_from_the_agents_improved_episodes(tmp_path):
    """``dqn.demonstrations.source=lookahead``: the smoke run's demonstrations are the starting agent's
    improved episodes, counted and timed in the log; the closed-loop expert is not needed."""
    cfg = compose_config("train", ["+experiment=smoke", "dqn.demonstrations.share=0.25", "dqn.demonstrations.episodes=4",
                                   "dqn.demonstrations.source=lookahead", "dqn.margin.weight=10"])
    assert not uses_expert(cfg)
    state = load_checkpoint(run_dqn(cfg, tmp_path, None, resolve_checkpoint(cfg.stages.classifier)))
    assert state["frames"] == 256
    logged = tmp_path / "logs/dqn/scalars/demonstrations"
    changed = float((logged / "changed_moves.csv").read_text().split(",")[1])
    assert 0 <= changed <= 1 and (logged / "final_similarity.csv").is_file()
    # The trained agent against its own improvement, on its run's validation sketches.
    result = lookahead.main([str(tmp_path / "checkpoints/dqn_last.pt"), "--candidates", "3", "--per-category", "1"])
    assert result["sketches"] == len(PAPER_CATEGORIES)
    assert result["lookahead"]["return"] >= result["greedy"]["return"] - 1e-4
    assert 0 <= result["lookahead"]["changed_moves"] <= 1
    assert 0 <= result["lookahead"]["decisive_moves"] <= 1 and 0 <= result["lookahead"]["decisive_gain"] <= 1
    first = lookahead.main([str(tmp_path / "checkpoints/dqn_last.pt"), "--candidates", "3", "--per-category", "1",
                            "--moves", "2"])
    assert result["lookahead"]["return"] + 1e-4 >= first["lookahead"]["return"] >= first["greedy"]["return"] - 1e-4
    assert first["lookahead"]["changed_moves"] <= 2 / cfg.dqn.total_strokes
    # The same agent's best moves, on its validation sketches and on copies one pixel away.
    moved = advantage_transfer.main([str(tmp_path / "checkpoints/dqn_last.pt"), "--candidates", "3",
                                     "--per-category", "1", "--moves", "0,5"])
    assert moved["sketches"] == len(PAPER_CATEGORIES) and list(moved["moves"]) == [0, 5]
    for row in moved["moves"].values():
        assert row["best_gain"] >= 0
        for name in advantage_transfer.OFFSETS:
            assert row[name]["gain_of_its_best"] <= row[name]["best_gain"] + 1e-4, "over the sketches with a copy"
            assert 0 < row[name]["sketches"] <= len(PAPER_CATEGORIES)
    # Its moves and drawings one pixel away; with the global stream's features zeroed, the network sees
    # only the patch around the pen and the time, which a move leaves as they are: it makes the same moves.
    agent = tmp_path / "checkpoints/dqn_last.pt"
    consistency = shift_consistency.main([str(agent), "--per-category", "1"])
    assert consistency["sketches"] == len(PAPER_CATEGORIES) and 0 < consistency["asked"] <= 1
    assert 0 <= consistency["agreement"] <= 1 and set(consistency["moved_similarity"]) == set(shift_consistency.OFFSETS)
    five = [consistency["similarity"], *consistency["moved_similarity"].values()]
    assert consistency["placement_mean"] == pytest.approx(sum(five) / 5)
    state = load_checkpoint(agent)
    last_convolution = [key for key in state["actor"] if "global_network.4." in key]
    assert len(last_convolution) == 2, "its weight and bias"
    for key in last_convolution:
        state["actor"][key] = torch.zeros_like(state["actor"][key])
    torch.save(state, tmp_path / "local_only.pt")
    local_only = shift_consistency.main([str(tmp_path / "local_only.pt"), "--per-category", "1"])
    assert local_only["agreement"] == 1.0
    assert local_only["gaining_moves"] == 0 or local_only["agreement_gaining"] == 1.0, "a zeroed agent may never gain"


@pytest.mark.usefixtures("quickdraw_root")
def test_a_run_reuses_the_demonstrations_an_earlier_run_kept(tmp_path):
    """Every run keeps its demonstrations: a resumed run reads them back, ``dqn.demonstrations.files``
    trains another run on them without rebuilding them, and a file made with other episode settings is
    refused by name."""
    overrides = ["+experiment=smoke", "dqn.demonstrations.share=0.25", "dqn.demonstrations.episodes=3",
                 "dqn.demonstrations.source=lookahead", "dqn.margin.weight=10"]
    first = tmp_path / "first"
    run_dqn(compose_config("train", overrides), first, None, resolve_checkpoint("checkpoints/classifier_paper13.pt"))
    kept = first / DEMONSTRATIONS
    episodes = load_checkpoint(kept)
    assert episodes["batch_size"] == [3, 16]
    agent = first / "checkpoints/dqn_last.pt"
    fit = label_fit.main([str(kept), str(agent), str(agent)])
    assert fit["states"] == 48 and 0 < fit["to_teach"] < 48
    assert fit["agents"][str(agent)] == {"taught": 0.0, "kept": 1.0}, "an agent measured against itself as start"
    logged = first / "logs/dqn/scalars/demonstrations/changed_moves.csv"
    run_dqn(compose_config("train", [*overrides, "resume=true", "dqn.max_total_strokes=512"]), first, None,
            resolve_checkpoint("checkpoints/classifier_paper13.pt"))
    assert load_checkpoint(first / "checkpoints/dqn_last.pt")["frames"] == 512
    assert len(logged.read_text().split()) == 1, "the resumed run read its demonstrations back, not rebuilt them"

    again = tmp_path / "again"
    cfg = compose_config("train", [*overrides, "seed=1", f"dqn.demonstrations.files=[{kept},{kept}]"])
    run_dqn(cfg, again, None, resolve_checkpoint(cfg.stages.classifier))
    joined = load_checkpoint(again / DEMONSTRATIONS)
    assert joined["batch_size"] == [6, 16], "both files' episodes, joined"
    assert torch.equal(joined["episodes"]["expert_action"][3:], episodes["episodes"]["expert_action"])
    assert not (again / "logs/dqn/scalars/demonstrations").exists(), "nothing was rebuilt"

    cfg = compose_config("train", [*overrides, "dqn.demonstrations.candidates=3", f"dqn.demonstrations.files=[{kept}]"])
    with pytest.raises(ValueError, match=rf"{kept}: its demonstrations were made with candidates=4, but this run has candidates=3"):
        run_dqn(cfg, tmp_path / "refused", None, resolve_checkpoint(cfg.stages.classifier))


@pytest.mark.usefixtures("quickdraw_root")
def test_a_return_gain_threshold_teaches_only_the_decisive_corrections(tmp_path):
    """``dqn.demonstrations.min_return_gain``: the margin's label is the improved move where it gained at
    least that much return over the agent's own, the agent's own elsewhere; ``label_fit`` counts the same
    labels; a file from before the gains were recorded is refused for it and joined without it."""
    overrides = ["+experiment=smoke", "dqn.demonstrations.share=0.25", "dqn.demonstrations.episodes=3",
                 "dqn.demonstrations.source=lookahead", "dqn.demonstrations.candidates=3", "dqn.margin.weight=10"]
    run_dqn(compose_config("train", overrides), tmp_path / "first", None,
            resolve_checkpoint("checkpoints/classifier_paper13.pt"))
    kept = tmp_path / "first" / DEMONSTRATIONS
    saved = load_checkpoint(kept)
    episodes = TensorDict(saved["episodes"], batch_size=saved["batch_size"])
    gains = episodes["lookahead_gain"][episodes["lookahead_gain"] > 0]
    assert len(gains) >= 2, "the smoke agent's rollouts change a few moves"
    threshold = float(gains.median())
    cfg = compose_config("train", [*overrides, f"dqn.demonstrations.min_return_gain={threshold}"])
    labels = margin_labels(cfg, episodes)
    decisive = episodes["lookahead_gain"] >= threshold
    assert torch.equal(labels[decisive], episodes["action"][decisive])
    assert torch.equal(labels[~decisive], episodes["agent_action"][~decisive])
    assert 0 < int((labels != episodes["agent_action"]).sum()) < len(gains), "fewer corrections than the rollouts made"
    start = str(tmp_path / "first/checkpoints/dqn_last.pt")
    everything = label_fit.label_fit(kept, start, [start])
    fewer = label_fit.label_fit(kept, start, [start], min_return_gain=threshold)
    assert fewer["to_teach"] < everything["to_teach"]

    old = tmp_path / "old.pt"
    torch.save({**saved, "episodes": {k: v for k, v in saved["episodes"].items()
                                      if k not in ("lookahead_gain", "agent_action")}}, old)
    with pytest.raises(ValueError, match=rf"{old}: its episodes have no lookahead_gain"):
        label_fit.label_fit(old, start, [start], min_return_gain=threshold)
    cfg = compose_config("train", [*overrides, f"dqn.demonstrations.min_return_gain={threshold}",
                                   f"dqn.demonstrations.files=[{kept},{old}]"])
    with pytest.raises(ValueError, match=rf"{old}: its episodes have no lookahead_gain"):
        run_dqn(cfg, tmp_path / "refused", None, resolve_checkpoint(cfg.stages.classifier))
    cfg = compose_config("train", [*overrides, f"dqn.demonstrations.files=[{kept},{old}]"])
    run_dqn(cfg, tmp_path / "joined", None, resolve_checkpoint(cfg.stages.classifier))
    assert load_checkpoint(tmp_path / "joined" / DEMONSTRATIONS)["batch_size"] == [6, 16]
