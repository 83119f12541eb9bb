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
  policy the pre-training learnt is exactly the one Double-DQN starts from;
* self-imitation (Oh et al., 2018), in its lower-bound Q-learning form (Tang, 2020): a transition
  of the agent's own finished episode carries ``"return_bound"``, the discounted return ``G`` that
  followed it. Any policy's return bounds the optimal value from below, so
  ``loss(Q(s, a), max(G, Q(s, a)))`` (weighted by ``"return_bound_weight"``) lifts ``Q(s, a)`` up to
  what the agent once achieved from there and never pulls it down: an exploratory action that drew
  more than the greedy one's value can overtake it, which the margin term on the expert's action
  alone never allows;
* Munchausen-DQN (Vieillard et al., 2020): the target adds ``alpha * clip(tau * log pi(a|s), clip, 0)``
  to the reward and bootstraps from the soft value ``sum_a' pi(a'|s') (Q(s', a') - tau * log pi(a'|s'))``
  instead of Double-DQN's argmax, ``pi = softmax(Q_target / tau)`` over the moves the agent may make.
  The bonus is a penalty on every action the target network's policy does not take, by how far it
  trails: implicit KL regularisation toward the previous policy, so a TD step re-ranks an action only
  where the returns say so for several target periods, not where a near-tie flips by noise;
* :class:`StateValue`: a separate state-value network ``V(s)`` added to every Q-value inside the TD
  error only (``dqn.state_value``). TD's targets differ from the pre-trained values mostly by a
  per-state amount (how much ink is left, how the episode will go); through one network that error
  is learnt by all 242 outputs at once and re-ranks actions on the way. ``V`` has its own weights
  and learning rate and absorbs it, so the Q-network's outputs move where one action's return
  differs from another's. ``V`` never changes the argmax, so the agent is the Q-network alone;
* the anchor (``dqn.anchor_weight``): ``loss(Q(s, .), Q_0(s, .))`` over every action of every sampled
  state, ``Q_0`` the network as the stage began (after calibration): a stage that teaches a few
  corrections (the lookahead's decisive moves) otherwise moves the Q-values of every other state too,
  and a fine-tuning on the network's own moves alone loses as much as one on the corrections.
"""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictParams
from torch import nn
from torchrl.envs.utils import step_mdp
from torchrl.objectives import DQNLoss
from torchrl.objectives.utils import distance_loss

from torchrl_sketch.envs.observation import stream_channels
from torchrl_sketch.models.qnet import OBSERVATION_KEYS, conv_out, expand_streams


class DQfDLoss(DQNLoss):
    """``DQNLoss(double_dqn=True)`` on n-step transitions with DQfD's large-margin term.

    Samples come from a replay buffer with :class:`torchrl.envs.transforms.MultiStepTransform`:
    ``("next", "reward")`` is the discounted sum of ``n_steps`` rewards and ``"next"`` the state
    ``n_steps`` later, so the target is ``r + gamma**n_steps * (1 - terminated) * Q_target(s', argmax_a Q(s', a))``.
    The margin term is ``mean_i w_i J_E(s_i)`` with ``w_i`` the sample's ``"margin_weight"`` (no
    key: no margin term); the TD term is weighted by ``td_weight``. With ``n_steps=1``, ``td_weight=1``
    and no margin this is exactly ``DQNLoss(double_dqn=True)``. A sample's ``"return_bound"`` and
    ``"return_bound_weight"`` add the self-imitation term of the module docstring. A sample's
    ``"priority_weight"`` (prioritized replay's importance weight) scales its TD term. With
    ``munchausen=(alpha, tau, clip)`` the target is Munchausen-DQN's (module docstring; one-step
    transitions with the current state's ``"action_mask"``). Returns
    ``"loss"`` (what to minimise), ``"loss_td"`` (before ``td_weight``), ``"loss_margin"``,
    ``"loss_self_imitation"``, ``"loss_anchor"`` (the anchor term before ``anchor_weight``),
    ``"self_imitation_active"`` (the share of self-imitation rows whose return lies above their
    Q-value) and ``"munchausen_bonus"`` (the bonus's batch mean), and writes each sample's
    ``|TD error|`` into the input as ``"td_error"``, the priority it goes back to the buffer with.
    """

    def __init__(self, value_network, *, gamma: float, n_steps: int, margin: float, loss_function: str,
                 action_space, td_weight: float, state_value: StateValue | None = None,
                 mask_next_actions: bool = False, munchausen: tuple[float, float, float] | None = None,
                 anchor_weight: float = 0.0) -> None:
        super().__init__(value_network, loss_function=loss_function, delay_value=True, double_dqn=True,
                         action_space=action_space)
        self.bootstrap_discount = float(gamma) ** int(n_steps)
        self.margin = float(margin)
        self.td_weight = float(td_weight)
        self.mask_next_actions = bool(mask_next_actions)
        self.munchausen = None if munchausen is None else tuple(float(value) for value in munchausen)
        self.state_value = state_value
        self.target_state_value = None if state_value is None else copy.deepcopy(state_value).requires_grad_(False)
        self.anchor_weight = float(anchor_weight)
        if self.anchor_weight > 0:  # a buffer copy, so a checkpoint keeps it and a resume restores it
            self.anchor_params = TensorDictParams(self.value_network_params.data.clone(), no_convert=True)

    @torch.no_grad()
    def set_anchor(self) -> None:
        """Hold the anchor term to the network as it is now (the stage's start, after calibration)."""
        if self.anchor_weight > 0:
            self.anchor_params.update_(self.value_network_params.data)

    @torch.no_grad()
    def sync_state_value(self) -> None:
        """Copy ``V``'s weights to its target copy (at every target-network sync)."""
        if self.state_value is not None:
            self.target_state_value.load_state_dict(self.state_value.state_dict())

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        current = tensordict.clone(False)
        with self.value_network_params.to_module(self.value_network, preserve_module_state=False):
            self.value_network(current)
        q_values = current.get("action_value")
        chosen = q_values.gather(-1, tensordict.get("action").unsqueeze(-1)).squeeze(-1)
        if self.state_value is not None:
            chosen = chosen + self.state_value(tensordict)
        with torch.no_grad():
            following = step_mdp(current, keep_other=False)
            next_allowed = following.get("action_mask") if self.mask_next_actions else None
            with self.target_value_network_params.to_module(self.value_network, preserve_module_state=False):
                next_q = self.value_network(following.clone(False)).get("action_value")
                if self.munchausen is not None:
                    target_q = self.value_network(tensordict.select(*OBSERVATION_KEYS).clone(False)).get("action_value")
            reward = tensordict.get(("next", "reward")).squeeze(-1)
            if self.munchausen is not None:
                alpha, tau, clip = self.munchausen
                next_value = soft_value(next_q.float(), tau, next_allowed)
                allowed = tensordict.get("action_mask") if self.mask_next_actions else None
                log_pi = scaled_log_policy(target_q.float(), tau, allowed)
                taken = log_pi.gather(-1, tensordict.get("action").unsqueeze(-1)).squeeze(-1)
                bonus = alpha * taken.clamp(clip, 0.0)
                reward = reward + bonus
            else:  # Double DQN: the online network picks the next move, the target network values it
                with self.value_network_params.data.to_module(self.value_network, preserve_module_state=False):
                    online_next = self.value_network(following.clone(False)).get("action_value")
                if next_allowed is not None:  # the agent's argmax skips the moves "action_mask" rules out
                    online_next = online_next.masked_fill(~next_allowed, -float("inf"))
                next_value = next_q.gather(-1, online_next.argmax(-1, keepdim=True)).squeeze(-1)
            if self.state_value is not None:
                next_value = next_value + self.target_state_value(following)
            alive = 1.0 - tensordict.get(("next", "terminated")).squeeze(-1).float()
            target = reward + self.bootstrap_discount * alive * next_value
        td_terms = distance_loss(chosen, target, self.loss_function)
        tensordict.set("td_error", (chosen - target).detach().abs())  # prioritized replay's new priorities
        importance = tensordict.get("priority_weight", None)
        loss_td = td_terms.mean() if importance is None else (importance * td_terms).mean()
        out = {"loss_td": loss_td.detach()}
        if self.munchausen is not None:
            out["munchausen_bonus"] = bonus.mean()
        loss = self.td_weight * loss_td
        weights = tensordict.get("margin_weight", None)
        if weights is not None:
            margin = (weights * large_margin_terms(q_values, tensordict.get("expert_action"), self.margin)).mean()
            out["loss_margin"] = margin.detach()
            loss = loss + margin
        if self.anchor_weight > 0:
            with torch.no_grad(), self.anchor_params.to_module(self.value_network, preserve_module_state=False):
                start_q = self.value_network(tensordict.select(*OBSERVATION_KEYS).clone(False)).get("action_value")
            anchor = distance_loss(q_values, start_q.to(q_values.dtype), self.loss_function).mean()
            out["loss_anchor"] = anchor.detach()
            loss = loss + self.anchor_weight * anchor
        bound_weight = tensordict.get("return_bound_weight", None)
        if bound_weight is not None:
            lift = distance_loss(chosen, torch.maximum(tensordict.get("return_bound"), chosen.detach()),
                                 self.loss_function)
            self_imitation = (bound_weight * lift).mean()
            out["loss_self_imitation"] = self_imitation.detach()
            bounded, above = bound_weight > 0, tensordict.get("return_bound") > chosen.detach()
            out["self_imitation_active"] = (above & bounded).sum() / bounded.sum().clamp_min(1)
            loss = loss + self_imitation
        out["loss"] = loss
        return TensorDict(out)


def scaled_log_policy(q_values: torch.Tensor, tau: float, allowed: torch.Tensor | None = None) -> torch.Tensor:
    """``tau * log softmax(Q / tau)`` ``[N, A]``: 0 for the greedy action, about ``Q(s, a) - max Q(s)`` for the
    others when ``tau`` is small; ``-inf`` where ``allowed`` (bool ``[N, A]``) is False."""
    if allowed is not None:
        q_values = q_values.masked_fill(~allowed, -float("inf"))
    return tau * torch.log_softmax(q_values / tau, dim=-1)


def soft_value(q_values: torch.Tensor, tau: float, allowed: torch.Tensor | None = None) -> torch.Tensor:
    """``sum_a pi(a) (Q(a) - tau log pi(a))`` ``[N]`` with ``pi = softmax(Q / tau)`` over the ``allowed`` actions:
    the entropy-regularised state value, ``max Q`` as ``tau -> 0``."""
    scaled = scaled_log_policy(q_values, tau, allowed)
    terms = torch.exp(scaled / tau) * (q_values - scaled)
    return torch.where(torch.isfinite(scaled), terms, torch.zeros_like(terms)).sum(-1)


class StateValue(nn.Module):
    """``V(s)``, float32 ``[B]``, from the global stream and time features of the Q-network's inputs.

    Two convolutions of the global stream (Table 1's first two layer shapes, narrower), then FC
    ``hidden`` beside the time features, then one output initialised to zero: at the first TD step
    ``V = 0`` and the loss is exactly the one without it. ``network_options`` are the Q-network's
    :attr:`~torchrl_sketch.models.qnet.QNetwork.options`, so ``V`` sees what the agent sees.
    """

    def __init__(self, network_options: dict, hidden: int) -> None:
        super().__init__()
        self.network_options = dict(network_options)
        options = self.network_options
        global_channels, _ = stream_channels(options["local_reference"], options["remaining_ink"], options["coordinates"])
        self.convolutions = nn.Sequential(
            nn.Conv2d(global_channels, 16, kernel_size=8, stride=4), nn.ReLU(),
            nn.Conv2d(16, 32, kernel_size=4, stride=2), nn.ReLU(), nn.Flatten(),
        )
        side = conv_out(conv_out(options["canvas_size"], 8, 4), 4, 2)
        inputs = 32 * side * side + 2 * bool(options["time_features"])
        self.head = nn.Sequential(nn.Linear(inputs, hidden), nn.ReLU(), nn.Linear(hidden, 1))
        nn.init.zeros_(self.head[-1].weight)
        nn.init.zeros_(self.head[-1].bias)

    def forward(self, tensordict: TensorDictBase) -> torch.Tensor:
        observation = {key: tensordict.get(key) for key in OBSERVATION_KEYS}
        global_stream, _, time = expand_streams(self.network_options, observation)
        features = [self.convolutions(global_stream)]
        if time is not None:
            features.append(time.to(features[0].dtype))
        return self.head(torch.cat(features, dim=-1)).squeeze(-1)


def fit_state_value(state_value: StateValue, actor, samples: TensorDictBase, returns: torch.Tensor, *, steps: int,
                    batch_size: int, lr: float, generator: torch.Generator, chunk: int = 1024) -> dict[str, float]:
    """Regress ``V(s)`` on ``G - Q(s, a)`` (the Q-network fixed) before the first TD step.

    ``samples`` hold the observation keys and ``"action"``, the action taken; ``returns`` the
    Monte-Carlo returns ``G`` that followed. Afterwards ``V(s) + Q(s, a)`` matches the returns, so
    TD's first targets agree with the values they correct instead of pulling every Q-value of a
    state the same way. Returns the RMS of ``G - V - Q`` before and after.
    """
    with torch.no_grad():
        taken = torch.cat([actor(samples[start : start + chunk].clone(False))["action_value"]
                           .gather(-1, samples[start : start + chunk]["action"].reshape(-1, 1)).squeeze(-1)
                           for start in range(0, len(samples), chunk)])
    residual = returns.to(taken) - taken

    def rms() -> float:
        with torch.no_grad():
            values = torch.cat([state_value(samples[start : start + chunk]) for start in range(0, len(samples), chunk)])
        return float((residual - values).square().mean().sqrt())

    before = rms()
    optimizer = torch.optim.Adam(state_value.parameters(), lr=lr)
    for _ in range(steps):
        index = torch.randint(len(samples), (batch_size,), generator=generator)
        loss = (state_value(samples[index]) - residual[index]).square().mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return {"state_value/rms_before": before, "state_value/rms_after": rms()}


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


def episode_returns(rewards: torch.Tensor, done: torch.Tensor, gamma: float) -> torch.Tensor:
    """Discounted returns ``[B, T]`` of steps ``[B, T]`` that hold whole episodes back to back: ``G_t =
    r_t + gamma (1 - done_t) G_{t+1}``, the last step ``done``."""
    returns = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[:, 0])
    for t in range(rewards.shape[1] - 1, -1, -1):
        running = rewards[:, t] + gamma * (~done[:, t]).to(rewards) * running
        returns[:, t] = running
    return returns


def monte_carlo_returns(rewards: torch.Tensor, gamma: float) -> torch.Tensor:
    """Discounted returns ``G_t = r_t + gamma G_{t+1}`` of whole episodes ``[E, T]`` (``G_T = 0``)."""
    return episode_returns(rewards, torch.zeros_like(rewards, dtype=torch.bool), gamma)
