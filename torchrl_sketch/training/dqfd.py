"""Deep Q-learning from Demonstrations (Hester et al., 2018) pieces on top of TorchRL's ``DQNLoss``.

Double DQN alone re-scales a network pre-trained with cross-entropy (its outputs are logits, not
returns) and, while doing so, perturbs the greedy ranking the pre-training learnt. DQfD keeps a
supervised signal during TD learning:

* :class:`DQfDLoss`: Double-DQN TD error on n-step returns plus the large-margin loss
  ``J_E = max_a [Q(s, a) + l(a_E, a)] - Q(s, a_E)`` (``l = margin`` for ``a != a_E``, 0 for the
  expert's action ``a_E``), weighted per sample by ``"margin_weight"``: DQfD applies it to
  demonstrations only (``dqn.margin.weight``); the agent's own transitions, labelled by the
  closed-loop expert as they are collected (DAgger's labels), get ``dqn.margin.agent_weight``
  annealed to ``agent_weight_end`` over training, so TD learning takes over where the returns
  disagree with the expert. ``"expert_action"`` is -1 on a sample without a label (weight 0);
* :func:`calibrate_value_offset`: before the first TD step, moves the Q-head from the logits'
  scale to the returns' without changing any ranking: every Q-value of a state gets the same
  offset ``u . h(s) + c`` (``h`` the FC 512 features), fitted by ridge regression so that
  ``Q(s, a_E)`` matches the expert's Monte-Carlo return (:func:`monte_carlo_returns`), or
  (``dqn.calibration.source=agent``) ``Q(s, a)`` of the greedy agent's own action its own return,
  so that TD's first targets are not systematically below the values they correct. Adding ``u``
  to every row of the last layer's weights and ``c`` to its biases is that offset, so the greedy
  policy the pre-training learnt is exactly the one Double-DQN starts from.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import step_mdp
from torchrl.objectives import DQNLoss
from torchrl.objectives.utils import distance_loss


class DQfDLoss(DQNLoss):
    """``DQNLoss(double_dqn=True)`` on n-step transitions with DQfD's large-margin term.

    Samples come from a replay buffer with :class:`torchrl.envs.transforms.MultiStepTransform`:
    ``("next", "reward")`` is the discounted sum of ``n_steps`` rewards and ``"next"`` the state
    ``n_steps`` later, so the target is ``r + gamma**n_steps * (1 - terminated) * Q_target(s', argmax_a Q(s', a))``.
    The margin term is ``mean_i w_i J_E(s_i)`` with ``w_i`` the sample's ``"margin_weight"`` (no
    key: no margin term). With ``n_steps=1`` and no margin this is exactly ``DQNLoss(double_dqn=True)``.
    Returns ``"loss"`` (what to minimise), ``"loss_td"`` and ``"loss_margin"``.
    """

    def __init__(self, value_network, *, gamma: float, n_steps: int, margin: float, loss_function: str,
                 action_space) -> None:
        super().__init__(value_network, loss_function=loss_function, delay_value=True, double_dqn=True,
                         action_space=action_space)
        self.bootstrap_discount = float(gamma) ** int(n_steps)
        self.margin = float(margin)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        current = tensordict.clone(False)
        with self.value_network_params.to_module(self.value_network, preserve_module_state=False):
            self.value_network(current)
        q_values = current.get("action_value")
        chosen = q_values.gather(-1, tensordict.get("action").unsqueeze(-1)).squeeze(-1)
        with torch.no_grad():
            following = step_mdp(current, keep_other=False)
            with self.value_network_params.data.to_module(self.value_network, preserve_module_state=False):
                next_action = self.value_network(following.clone(False)).get("action")
            with self.target_value_network_params.to_module(self.value_network, preserve_module_state=False):
                next_q = self.value_network(following).get("action_value")
            next_value = next_q.gather(-1, next_action.unsqueeze(-1)).squeeze(-1)
            reward = tensordict.get(("next", "reward")).squeeze(-1)
            alive = 1.0 - tensordict.get(("next", "terminated")).squeeze(-1).float()
            target = reward + self.bootstrap_discount * alive * next_value
        loss_td = distance_loss(chosen, target, self.loss_function).mean()
        out = {"loss_td": loss_td.detach()}
        loss = loss_td
        weights = tensordict.get("margin_weight", None)
        if weights is not None:
            margin = (weights * large_margin_terms(q_values, tensordict.get("expert_action"), self.margin)).mean()
            out["loss_margin"] = margin.detach()
            loss = loss + margin
        out["loss"] = loss
        return TensorDict(out)


def large_margin_terms(q_values: torch.Tensor, expert_action: torch.Tensor, margin: float) -> torch.Tensor:
    """DQfD's ``J_E`` per sample, ``[N]``: zero once ``Q(s, a_E)`` leads every other action by ``margin``,
    and zero where ``expert_action`` is -1 (no label)."""
    labelled = expert_action.reshape(-1) >= 0
    expert = expert_action.reshape(-1, 1).clamp(min=0)
    margins = torch.full_like(q_values, margin).scatter(-1, expert, 0.0)
    terms = (q_values + margins).amax(-1) - q_values.gather(-1, expert).squeeze(-1)
    return torch.where(labelled, terms, torch.zeros_like(terms))


def large_margin_loss(q_values: torch.Tensor, expert_action: torch.Tensor, margin: float) -> torch.Tensor:
    """:func:`large_margin_terms` averaged over a batch."""
    return large_margin_terms(q_values, expert_action, margin).mean()


@torch.no_grad()
def calibrate_value_offset(network, samples: TensorDictBase, returns: torch.Tensor, ridge: float,
                           chunk: int = 1024) -> dict[str, float]:
    """Fit and apply the per-state offset of the module docstring; returns the fit's RMS error before and after.

    ``network`` is the actor's :class:`~torchrl_sketch.models.SketchQNetwork`; ``samples`` hold its
    observation keys and ``"action"``, the action taken; ``returns`` are the returns that followed.
    """
    from torchrl_sketch.models.qnet import OBSERVATION_KEYS

    qnet, last = network.qnet, network.qnet.output_network[-1]
    features, taken_q = [], []
    for start in range(0, len(samples), chunk):
        part = samples[start : start + chunk]
        streams = qnet.expand({key: part[key] for key in OBSERVATION_KEYS}, torch.bfloat16 if network.bf16 else torch.float32)
        with torch.autocast(streams[0].device.type, dtype=torch.bfloat16, enabled=network.bf16):
            hidden = qnet.hidden(*streams).float()
        features.append(hidden)
        taken_q.append(last(hidden).gather(-1, part["action"].reshape(-1, 1)).squeeze(-1))
    hidden, taken_q = torch.cat(features), torch.cat(taken_q)
    design = torch.cat([hidden, torch.ones_like(hidden[:, :1])], dim=1)
    residual = returns.to(design) - taken_q
    gram = design.T @ design + ridge * torch.eye(design.shape[1], device=design.device)
    offset = torch.linalg.solve(gram, design.T @ residual)
    last.weight.add_(offset[:-1].to(last.weight.dtype))
    last.bias.add_(offset[-1].to(last.bias.dtype))
    return {"calibration/rms_before": float(residual.square().mean().sqrt()),
            "calibration/rms_after": float((residual - design @ offset).square().mean().sqrt())}


def monte_carlo_returns(rewards: torch.Tensor, gamma: float) -> torch.Tensor:
    """Discounted returns ``G_t = r_t + gamma G_{t+1}`` of whole episodes ``[E, T]`` (``G_T = 0``)."""
    returns = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[:, 0])
    for t in range(rewards.shape[1] - 1, -1, -1):
        running = rewards[:, t] + gamma * running
        returns[:, t] = running
    return returns
