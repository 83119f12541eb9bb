"""The agent improved by its own rollouts: one step of policy iteration, for demonstrations and for planning.

At every move the greedy agent's ``candidates`` best actions by Q (the revisit mask applied) are
each tried in a copy of the episode, and the copy is then drawn to the episode's end by the greedy
agent itself. The action whose copy scores the highest return (the sum of the environment's
rewards from that move on) is made; ties go to the agent's own choice. The environment is
deterministic and so is the greedy agent, so every return is exact: the improved policy is at
least as good as the agent from every state it visits (the policy improvement theorem;
Bertsekas' rollout algorithm; the expert of Expert Iteration, Anthony et al. 2017).

Each move also records the agent's own choice (``"agent_action"``) and how much return the move
made gains over it (``"lookahead_gain"``, 0 where they agree). Along an improved episode these
gains sum to exactly its return minus the agent's own from the same start (the
performance-difference identity of an undiscounted, deterministic episode), so they say which
corrections hold the improvement.

Two uses: the improved episodes, with the action made as ``"expert_action"``, are the
demonstrations of ``dqn.demonstrations.source=lookahead`` (DQfD's margin and TD then teach the
network the moves where its own returns disagree with it); and :func:`lookahead_policy` plans
with it at decision time, where evaluation (``eval.lookahead_candidates``) and the robot
(``lookahead_candidates``) ask for it.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_sketch.envs.sketch_env import SketchEnv


class RolloutLookahead(TensorDictModuleBase):
    """Policy for ``episodes`` (whose state it reads): each move the best of ``actor``'s top ``candidates``.

    ``branches_for(n)`` builds an environment of ``n`` episodes over the same references and rewards,
    where candidates are played out. ``actor`` is a greedy ``QValueActor`` whose argmax follows
    ``"action_mask"``; it is called in eval mode and not trained here. The rollout of the move made
    is the agent's own continuation from the next state, so it is kept as the next move's own
    candidate and only the other ``candidates - 1`` are played out. With ``moves`` set, only each
    episode's first ``moves`` moves are improved; after them the agent follows the continuation of
    the last move made, which is its own greedy play. Keeps the return gained by each move in
    :attr:`move_gains` (0 where the improved choice is the agent's own).
    """

    def __init__(self, actor, episodes: SketchEnv, branches_for: Callable[[int], SketchEnv], candidates: int,
                 moves: int | None = None) -> None:
        super().__init__()
        if candidates < 1:
            raise ValueError(f"candidates must be >= 1, got {candidates}")
        if moves is not None and moves < 1:
            raise ValueError(f"moves must be >= 1 (None: every move), got {moves}")
        self.in_keys, self.out_keys = list(actor.in_keys), ["action", "agent_action", "lookahead_gain"]
        self.actor, self.episodes, self.candidates, self.moves = actor, episodes, int(candidates), moves
        self.branches_for, self.branches = branches_for, {}
        self.move = 0  # moves made since the episodes started
        self.move_gains: list[torch.Tensor] = []  # [B] per move, on the episodes' device (no sync per move)
        self.continuation = None  # (rewards, actions) [B, 1, L] of the agent from the current state on

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        first = self.continuation is None  # the episodes' first move
        if first:
            self.move = 0
        planned = self.candidates > 1 and (self.moves is None or self.move < self.moves)
        self.move += 1
        values = masked_q_values(self.actor, tensordict) if first or planned else None
        if first:
            self.continuation = self.rollouts(values.argmax(1, keepdim=True))
        own_rewards, own_actions = self.continuation
        own = own_actions[:, :, 0]  # the agent's own choice: what its continuation makes first
        rewards, actions = own_rewards, own_actions
        if planned:
            others = values.scatter(1, own, -float("inf")).topk(self.candidates - 1, dim=1).indices
            other_rewards, other_actions = self.rollouts(others)
            rewards, actions = torch.cat([own_rewards, other_rewards], 1), torch.cat([own_actions, other_actions], 1)
        best = rewards.sum(2).argmax(1, keepdim=True)  # the first of equal returns: the agent's own where it ties
        rows = torch.arange(len(best))
        chosen_rewards, chosen_actions = rewards[rows, best[:, 0]], actions[rows, best[:, 0]]
        gain = chosen_rewards.sum(1) - own_rewards[:, 0].sum(1)
        self.move_gains.append(gain)
        tensordict["action"], tensordict["agent_action"] = chosen_actions[:, 0], own[:, 0]
        tensordict["lookahead_gain"] = gain
        more = chosen_actions.shape[1] > 1
        self.continuation = (chosen_rewards[:, None, 1:], chosen_actions[:, None, 1:]) if more else None
        return tensordict

    @property
    def changed_gains(self) -> torch.Tensor:
        """The return gained by each move the improved choice changed, on the CPU. A changed move's gain
        is always positive (ties go to the agent's own choice), so it is the moves with a gain above 0."""
        gains = torch.cat(self.move_gains).cpu() if self.move_gains else torch.zeros(0)
        return gains[gains > 0]

    @property
    def changed_moves(self) -> int:
        """How many moves the improved choice changed."""
        return len(self.changed_gains)

    def rollouts(self, candidates: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The rewards and actions ``[B, K, L]`` from now to the episode's end (``L`` moves) of each
        candidate ``[B, K]`` played in a copy of its episode, the greedy agent after it."""
        batch, count = candidates.shape
        if count not in self.branches:
            self.branches[count] = self.branches_for(count * batch)
        branches = self.branches[count]
        branches.copy_episodes(self.episodes, count)
        actions = [candidates.reshape(-1)]
        reward, done = branches.advance(actions[0])
        rewards = [reward.squeeze(1)]
        while not bool(done.all()):  # the episodes started together, so they all end at this step
            actions.append(self.actor(branches.observe())["action"])
            reward, done = branches.advance(actions[-1])
            rewards.append(reward.squeeze(1))
        return (torch.stack(rewards, 1).reshape(batch, count, -1), torch.stack(actions, 1).reshape(batch, count, -1))


def masked_q_values(actor, tensordict: TensorDictBase) -> torch.Tensor:
    """``actor``'s Q-values ``[B, A]`` (float32) of the observation, -inf where ``"action_mask"`` rules a
    move out: the candidates' ranking, whose argmax is the agent's own move."""
    values = actor(tensordict.clone(False))["action_value"].float()
    return values.masked_fill(~tensordict["action_mask"], -float("inf"))


def decisive_labels(episodes: TensorDictBase, min_return_gain: float, source: object = "the episodes") -> torch.Tensor:
    """The labels the margin teaches on improved ``episodes``: every move made (``"expert_action"``), or
    with ``min_return_gain > 0`` the move made only where it gained at least that much return over the
    agent's own choice, and the agent's own choice elsewhere: the corrections that hold the
    improvement, without the many that gain next to nothing."""
    if min_return_gain <= 0:
        return episodes["expert_action"]
    require_gains(episodes, min_return_gain, source)
    return torch.where(episodes["lookahead_gain"] >= min_return_gain, episodes["action"], episodes["agent_action"])


def require_gains(episodes, min_return_gain: float, source: object) -> None:
    """Refuse, naming ``source``, episodes (a TensorDict or its dict) made before the lookahead recorded
    its gains, where a ``min_return_gain`` needs them."""
    if min_return_gain > 0 and "lookahead_gain" not in episodes:
        raise ValueError(f"{source}: its episodes have no lookahead_gain (made before the lookahead recorded it), "
                         f"but a min_return_gain of {min_return_gain:g} needs it; expected the demonstrations of a "
                         "newer source=lookahead run, or min_return_gain=0")


def planning_env(env: SketchEnv, num_envs: int) -> SketchEnv:
    """``num_envs`` environments over ``env``'s references with its dynamics and penalties, every move
    rewarded by its similarity gain (no classifier phase): where a planner plays its candidates out, so
    that a return ranks them by the drawing's final similarity."""
    return SketchEnv(env.references, batch_size=num_envs, device=env.device, pixel_strokes=env.total_strokes,
                     total_strokes=env.total_strokes, similarity_scale=env.similarity_scale,
                     step_penalty=env.step_penalty, slow_threshold=env.slow_threshold, canvas_size=env.canvas_size,
                     carry_keys=env.carry_keys)


def planned_moves(candidates: int, moves: int | None) -> int | None:
    """``moves`` as a report states it: None where one candidate plans nothing, so the setting has no effect."""
    return moves if candidates > 1 else None


def lookahead_policy(actor, env: SketchEnv, candidates: int, moves: int | None = None):
    """How an agent acts in ``env``: greedily (``actor`` itself) for ``candidates == 1``, else improved by
    rollouts of its top ``candidates`` actions in :func:`planning_env` copies of ``env`` at every move, or
    at each episode's first ``moves`` moves (:class:`RolloutLookahead`; it costs ``candidates - 1``
    rollouts to the episode's end per improved move). The episodes must all start together, as
    :func:`~torchrl_sketch.envs.rollout.run_episodes` starts them."""
    if candidates < 1:
        raise ValueError(f"lookahead candidates must be >= 1 (1: the greedy agent), got {candidates}")
    if candidates == 1:
        return actor
    return RolloutLookahead(actor, env, lambda size: planning_env(env, size), candidates, moves)
