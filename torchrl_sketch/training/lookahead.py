"""The agent improved by its own rollouts: one step of policy iteration, as demonstrations for Double-DQN.

At every move the greedy agent's ``candidates`` best actions by Q (the revisit mask applied) are each
tried in a copy of the episode, and the copy is then drawn to the episode's end by the greedy agent
itself. The action whose copy scores the highest return (the sum of the training environment's
rewards from that move on) is made; ties go to the agent's own choice. The environment is
deterministic and so is the greedy agent, so every return is exact: the improved policy is at least
as good as the agent from every state it visits (the policy improvement theorem; Bertsekas'
rollout algorithm; as the expert of Expert Iteration, Anthony et al. 2017). Its episodes, with the
action it made as ``"expert_action"``, are the demonstrations of ``dqn.demonstrations.source=lookahead``:
DQfD's margin and TD then teach the network the few moves where its own returns disagree with it.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_sketch.envs.sketch_env import SketchEnv


class RolloutLookahead(TensorDictModuleBase):
    """Policy for ``episodes`` (whose state it reads): each move the best of ``actor``'s top ``candidates``.

    ``branches`` is an environment of ``candidates * episodes.batch_size`` over the same references
    and rewards, where the candidates are played out. ``actor`` is a greedy ``QValueActor`` whose argmax
    follows ``"action_mask"``; it is called in eval mode and not trained here. Counts the moves where the
    improved choice differs from the agent's in :attr:`changed_moves`.
    """

    def __init__(self, actor, episodes: SketchEnv, branches: SketchEnv, candidates: int) -> None:
        super().__init__()
        if candidates < 1:
            raise ValueError(f"candidates must be >= 1, got {candidates}")
        self.in_keys, self.out_keys = list(actor.in_keys), ["action"]
        self.actor, self.episodes, self.branches, self.candidates = actor, episodes, branches, int(candidates)
        self.changed_moves = 0

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        values = self.actor(tensordict.clone(False))["action_value"].float()
        values = values.masked_fill(~tensordict["action_mask"], -float("inf"))
        candidates = values.topk(self.candidates, dim=1).indices  # column 0: the agent's own choice
        returns = self.rollout_returns(candidates)
        best = returns.argmax(1, keepdim=True)  # the first of equal returns: the agent's own where it ties
        self.changed_moves += int((best != 0).sum())
        tensordict["action"] = candidates.gather(1, best).squeeze(1)
        return tensordict

    def rollout_returns(self, candidates: torch.Tensor) -> torch.Tensor:
        """The return from now to the episode's end of each candidate ``[B, K]``, the greedy agent after it."""
        branches = self.branches
        branches.copy_episodes(self.episodes, self.candidates)
        reward, done = branches.advance(candidates.reshape(-1))
        returns = reward.squeeze(1)
        while not bool(done.all()):  # the episodes started together, so they all end at this step
            reward, done = branches.advance(self.actor(branches.observe())["action"])
            returns = returns + reward.squeeze(1)
        return returns.reshape(-1, self.candidates)
