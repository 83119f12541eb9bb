"""Double-DQN training of the sketching agent with TorchRL (paper section 4.2, Table 2).

The loop reads top to bottom like TorchRL's ``sota-implementations/dqn``: build the batched
environment and the pre-trained Q-network, wrap it with epsilon-greedy exploration, collect with a
TorchRL ``Collector``, store transitions in a replay buffer, and for every collected batch run
``updates_per_batch`` steps of the loss with a ``HardUpdate`` target network.

Schedule. Table 2's counts are strokes (environment steps): ``max_total_strokes`` of training and
a target-network sync every ``target_update`` strokes, whatever ``updates_per_batch`` is. Updates
start once the replay buffer holds ``warmup_frames`` transitions.

Beyond the paper, each a switch of ``conf/dqn`` that ``+experiment=paper`` leaves off
(:mod:`torchrl_sketch.training.dqfd`): n-step returns (``n_steps``), demonstrations kept in their own
buffer and sampled at a fixed share of every batch (``demonstrations``: the closed-loop expert's, or the
starting agent's own improved by its rollouts, :mod:`torchrl_sketch.training.lookahead`), DQfD's
large-margin loss on the expert's action for those demonstrations (``margin.weight``) and, annealed
over training, for the agent's own transitions labelled by the closed-loop expert as they are
collected (``margin.agent_weight`` -> ``margin.agent_weight_end``), and a calibration of the Q-head
to the expert's (or the greedy agent's own) Monte-Carlo returns before the first TD step that leaves
the greedy policy unchanged (``calibration.enabled``, ``calibration.source``), a TD weight beside
the margin's (``td_weight``), and a separate state-value network inside the TD error that absorbs
the per-state part of it (``state_value``), and prioritized replay of the agent's transitions
(Schaul et al., 2016; TorchRL's ``TensorDictPrioritizedReplayBuffer``): sampled in proportion to
``|TD error| ** alpha``, each weighted by its importance weight, ``beta`` annealed to ``beta_end``
(``prioritized``), and self-imitation on the agent's own finished episodes, a share of every batch
drawn from them with the return that followed each transition as a lower bound on its Q-value
(Oh et al., 2018; Tang, 2020; ``self_imitation``), Munchausen-DQN's scaled log-policy bonus and
soft bootstrap (Vieillard et al., 2020; ``munchausen``), jump-start episodes whose first moves
are the expert's (Uchendu et al., 2023; ``guide``), and episodes restarted from states of the agent's
own failed episodes (``restart``), and the choice of layers the stage updates, the rest kept as
pre-trained (``trained_layers``).

Checkpoints are atomic and carry everything needed to resume with the same step count; every
``eval.interval`` strokes the greedy agent redraws the validation sketches (``eval/similarity``),
and with ``eval.keep_best`` the best of those agents is kept as ``dqn_best.pt`` and returned.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
import tqdm
from hydra.utils import instantiate
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, PrioritizedSampler, ReplayBuffer, TensorDictPrioritizedReplayBuffer
from torchrl.envs.transforms import MultiStepTransform
from torchrl.modules import EGreedyModule
from torchrl.objectives import DQNLoss, HardUpdate

from torchrl_sketch import canvas
from torchrl_sketch.config import DemonstrationSource, TrainedLayers, to_container
from torchrl_sketch.envs import SketchEnv
from torchrl_sketch.envs.episode_metrics import unfinished
from torchrl_sketch.envs.observation import translated_at_random
from torchrl_sketch.models import agent_state, load_classifier_reward
from torchrl_sketch.models.qnet import OBSERVATION_KEYS, QNetwork, qvalue_actor_of
from torchrl_sketch.runs import load_checkpoint, save_checkpoint
from torchrl_sketch.training.common import (
    evaluation_references,
    greedy_similarity,
    log_metrics,
    make_expert,
    make_logger,
    starting_network,
    training_references,
)
from torchrl_sketch.training.dqfd import (
    DQfDLoss,
    StateValue,
    calibrate_value_offset,
    episode_returns,
    fit_state_value,
    monte_carlo_returns,
)
from torchrl_sketch.training.expert import EXPERT_IN_KEYS, SketchExpert, expert_policy
from torchrl_sketch.training.lookahead import RolloutLookahead, decisive_labels, require_gains

CHECKPOINT = "checkpoints/dqn_last.pt"
BEST_CHECKPOINT = "checkpoints/dqn_best.pt"
DEMONSTRATIONS = "checkpoints/demonstrations.pt"
LOSS_KEYS = (*OBSERVATION_KEYS, "action_mask", "action",
             *(("next", key) for key in (*OBSERVATION_KEYS, "action_mask", "reward", "terminated")))
"""What the TD loss reads of a transition."""


def make_env(cfg: DictConfig, references, theta, device: torch.device, seed: int, batch_size: int) -> SketchEnv:
    """The batched training environment of ``conf/env``: Double-DQN's pixel and Theta reward phases."""
    return instantiate(cfg.env, references=references, theta=theta, batch_size=batch_size, device=device, seed=seed)


class _EnvFactory:
    """Picklable constructor, so TorchRL's multi-process collectors can build the env in each worker.

    Worker processes run their environment with one torch thread (the collector's default).
    """

    def __init__(self, cfg: DictConfig, references, categories: list[str], classifier_path: Path, seed: int,
                 batch_size: int):
        self.cfg, self.references, self.categories = cfg, references, categories
        self.classifier_path, self.seed, self.batch_size = classifier_path, seed, batch_size

    def __call__(self) -> SketchEnv:
        device = torch.device(self.cfg.device)
        theta = load_classifier_reward(self.classifier_path, env_categories=self.categories, device=device)
        return make_env(self.cfg, self.references, theta, device, self.seed, self.batch_size)


def make_replay_buffer(cfg: DictConfig, capacity: int, device: torch.device, prioritized: bool = False) -> ReplayBuffer:
    """Replay over ``[capacity / envs, envs]`` transitions, n-step returns when ``dqn.n_steps > 1``.

    Uniform, or with ``prioritized`` in proportion to ``|TD error| ** dqn.prioritized.alpha`` (new
    transitions at the largest priority so far); its samples then carry ``"index"`` and
    ``"priority_weight"``, and the loss's ``"td_error"`` goes back with ``update_tensordict_priority``.
    """
    transform = MultiStepTransform(int(cfg.dqn.n_steps), float(cfg.dqn.gamma)) if cfg.dqn.n_steps > 1 else None
    storage = LazyTensorStorage(capacity, ndim=2, device=device)
    if prioritized:
        return TensorDictPrioritizedReplayBuffer(
            alpha=float(cfg.dqn.prioritized.alpha), beta=float(cfg.dqn.prioritized.beta), priority_key="td_error",
            storage=storage, transform=transform, batch_size=int(cfg.dqn.batch_size))
    return ReplayBuffer(storage=storage, transform=transform, batch_size=int(cfg.dqn.batch_size))


TREES = ("_sum_tree", "_min_tree")
"""A prioritized sampler's segment trees: C++ objects that ``weights_only`` loading refuses."""


def replay_state(buffer: ReplayBuffer) -> dict:
    """``buffer.state_dict()``, a prioritized sampler's segment trees as tensors of their leaves, so that
    the checkpoint still loads with ``weights_only``."""
    state = buffer.state_dict()
    if isinstance(buffer.sampler, PrioritizedSampler):
        leaves = torch.arange(buffer.sampler.max_size)
        state["_sampler"] = {**state["_sampler"], **{key: state["_sampler"][key].at(leaves) for key in TREES}}
    return state


def load_replay_state(buffer: ReplayBuffer, state: dict) -> None:
    """Inverse of :func:`replay_state`: the leaves go back into segment trees of the buffer's own type."""
    if isinstance(buffer.sampler, PrioritizedSampler):
        trees = buffer.sampler.state_dict()  # fresh copies of the sampler's (empty) trees
        leaves = torch.arange(buffer.sampler.max_size)
        for key in TREES:
            trees[key].update(leaves, state["_sampler"][key])
        state = {**state, "_sampler": {**state["_sampler"], **{key: trees[key] for key in TREES}}}
    buffer.load_state_dict(state)


def annealed(cfg: DictConfig, start: float, end: float, frames: int) -> float:
    """A setting after ``frames`` strokes, moved linearly from ``start`` to ``end`` over ``dqn.max_total_strokes``."""
    progress = min(frames / cfg.dqn.max_total_strokes, 1.0)
    return float(start + (end - start) * progress)


def importance_beta(cfg: DictConfig, frames: int) -> float:
    """Prioritized replay's importance exponent after ``frames`` strokes: linear from ``beta`` to ``beta_end``."""
    return annealed(cfg, cfg.dqn.prioritized.beta, cfg.dqn.prioritized.beta_end, frames)


def uses_margin(cfg: DictConfig) -> bool:
    """Whether the large-margin loss is on for any sample."""
    margin = cfg.dqn.margin
    return margin.weight > 0 or labels_agent_transitions(cfg)


def labels_agent_transitions(cfg: DictConfig) -> bool:
    """Whether the agent's own transitions carry the expert's action (their margin weight is ever > 0)."""
    margin = cfg.dqn.margin
    return margin.agent_weight > 0 or margin.agent_weight_end > 0


def agent_margin_weight(cfg: DictConfig, frames: int) -> float:
    """The margin weight of the agent's transitions after ``frames`` strokes: linear from start to end."""
    return annealed(cfg, cfg.dqn.margin.agent_weight, cfg.dqn.margin.agent_weight_end, frames)


def make_loss(cfg: DictConfig, actor, action_spec) -> DQNLoss:
    """TorchRL's ``DQNLoss(double_dqn=True)`` (the paper), or :class:`DQfDLoss` once a switch beyond it is on.

    ``actor`` is the unmasked Q-value actor: the loss reads every action's Q-value (the demonstrations'
    actions and the margin term included); with ``model.avoid_revisits`` only the bootstrap's argmax
    follows the next state's ``"action_mask"``, as the acting agent does.
    """
    dqn = cfg.dqn
    plain = (dqn.n_steps == 1 and not uses_margin(cfg) and dqn.td_weight == 1 and not dqn.state_value.enabled
             and not cfg.model.avoid_revisits and not dqn.prioritized.enabled and dqn.self_imitation.share == 0
             and dqn.munchausen.alpha == 0 and dqn.anchor_weight == 0)
    if plain:
        loss = DQNLoss(actor, loss_function=dqn.loss_function.value, delay_value=True, double_dqn=True,
                       action_space=action_spec)
        loss.make_value_estimator(gamma=dqn.gamma)
        return loss
    state_value = (StateValue(actor.module[0].module.qnet.options, int(dqn.state_value.hidden))
                   if dqn.state_value.enabled else None)
    return DQfDLoss(actor, gamma=dqn.gamma, n_steps=dqn.n_steps, margin=dqn.margin.margin,
                    loss_function=dqn.loss_function.value, action_space=action_spec, td_weight=dqn.td_weight,
                    state_value=state_value, mask_next_actions=bool(cfg.model.avoid_revisits),
                    munchausen=(dqn.munchausen.alpha, dqn.munchausen.tau, dqn.munchausen.clip)
                    if dqn.munchausen.alpha > 0 else None, anchor_weight=dqn.anchor_weight)


def freeze_untrained_layers(qnet: QNetwork, trained_layers: TrainedLayers) -> None:
    """Keep the layers that ``dqn.trained_layers`` leaves out at their pre-trained weights (no gradient, so no
    Adam step): the supervised stage learnt those features from far more states than the replay buffer holds."""
    trained = {TrainedLayers.all: qnet, TrainedLayers.fc: qnet.output_network,
               TrainedLayers.head: qnet.output_network[-1]}[TrainedLayers(trained_layers)]
    qnet.requires_grad_(False)
    trained.requires_grad_(True)


def make_optimizer(cfg: DictConfig, loss_module: DQNLoss) -> torch.optim.Adam:
    """Adam at ``optim.lr`` on the Q-network, and at ``dqn.state_value.lr`` on ``V`` when it is on."""
    state_value = getattr(loss_module, "state_value", None)
    value_ids = {id(p) for p in state_value.parameters()} if state_value is not None else set()
    frozen_ids = {id(p) for p in loss_module.target_state_value.parameters()} if state_value is not None else set()
    groups = [{"params": [p for p in loss_module.parameters() if p.requires_grad and id(p) not in value_ids | frozen_ids]}]
    if state_value is not None:
        groups.append({"params": list(state_value.parameters()), "lr": float(cfg.dqn.state_value.lr)})
    # The fused kernel updates every parameter tensor in one pass (several times faster on CPU).
    return torch.optim.Adam(groups, lr=cfg.optim.lr, fused=True)


class FinishedEpisodes:
    """The agent's collected transitions, held until their episode ends, then given the discounted return
    that followed each one (``"return_bound"``, self-imitation's lower bound on its Q-value).

    Every episode of the batched env lasts ``total_strokes`` steps and they start together, so one step
    ends them all and the collector's ``[B, T]`` batches are cut there.
    """

    def __init__(self, gamma: float) -> None:
        self.gamma, self.pending = float(gamma), []  # the batches of the episodes under way

    def add(self, data: TensorDict) -> TensorDict | None:
        """Append a collector batch; return the transitions ``[N]`` of the episodes it ended, or None."""
        data = data.select(*LOSS_KEYS, ("next", "done")).clone()  # the collector may reuse its batch
        done = data["next", "done"].squeeze(-1)
        ends = done.all(0)
        if not torch.equal(done.any(0), ends):
            raise RuntimeError("dqn.self_imitation needs the batched env's episodes to end together, but at steps "
                               f"{done.any(0).logical_and(~ends).nonzero().flatten().tolist()} of this batch only some did")
        if not ends.any():
            self.pending.append(data)
            return None
        cut = int(ends.nonzero().max()) + 1
        finished = torch.cat([*self.pending, data[:, :cut]], dim=1)  # one copy per episode, not per batch
        self.pending = [data[:, cut:]] if cut < data.shape[1] else []
        finished["return_bound"] = episode_returns(finished["next", "reward"].squeeze(-1),
                                                   finished["next", "done"].squeeze(-1), self.gamma)
        return finished.exclude(("next", "done")).reshape(-1)


class GuidedStart(TensorDictModuleBase):
    """Jump-start RL's guide (Uchendu et al., 2023, its random-switching form): the closed-loop expert
    makes the first ``h`` moves of each training episode and the epsilon-greedy agent the rest, ``h``
    drawn uniformly from ``0..horizon`` as the episode starts.

    The agent so starts from partial drawings of a policy better than its own; its moves from there,
    and the expert's before, go into the replay buffer like any other. The training loop lowers
    :attr:`horizon` as training goes (:func:`guide_horizon`); evaluation never sees the guide.
    """

    in_keys = [*EXPERT_IN_KEYS, "action"]
    out_keys = ["action"]

    def __init__(self, expert: SketchExpert, horizon: int, generator: torch.Generator) -> None:
        super().__init__()
        self.expert, self.horizon, self.generator = expert, int(horizon), generator
        self.switch = None  # per env: the step at which the agent takes over

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        step = tensordict.get("step_count").reshape(-1)
        starting = step == 0
        if self.switch is None:
            self.switch = torch.zeros_like(step)
        if starting.any():
            drawn = torch.randint(self.horizon + 1, (int(starting.sum()),), generator=self.generator)
            self.switch[starting] = drawn.to(step.device)
        guided = step < self.switch
        if guided.any():
            expert_action = self.expert(*(tensordict.get(key) for key in EXPERT_IN_KEYS)).reshape(-1)
            action = tensordict.get("action")
            tensordict.set("action", torch.where(guided, expert_action, action.reshape(-1)).reshape(action.shape))
        return tensordict


RESTART_KEYS = ("reference_id", "canvas", "pen", "pen_down", "step_count")
"""What :meth:`SketchEnv.restore` needs of an observed state."""


class FailedStates:
    """Resets into the states where the agent's own episodes failed: the agent returns to a state of one
    of its unfinished drawings and tries again from there (as Go-Explore returns to a state before it
    explores, Ecoffet et al. 2021; the reverse curricula of Florensa et al. 2017 and Salimans and Chen
    2018 reset along a demonstration instead).

    As the collector's batches come in (:meth:`add`), each environment keeps ``per_episode`` states of
    its current episode drawn uniformly (reservoir sampling) from those right after a move that inked
    a new pixel (so :meth:`SketchEnv.restore` rebuilds them exactly), and when the episode ends with
    reference ink left (:func:`~torchrl_sketch.envs.episode_metrics.unfinished`) they join a pool of the
    latest ``capacity`` such states, a TorchRL replay buffer. Set as the env's
    :attr:`~SketchEnv.restarts`, the pool makes each reset start with probability ``share`` from one of
    them, the canvas, the pen and the step count as they were, so the remaining moves are those the
    agent had left there; restarted episodes that fail feed the pool in turn.
    """

    def __init__(self, share: float, per_episode: int, capacity: int, num_envs: int, canvas_size: int,
                 generator: torch.Generator) -> None:
        self.share, self.per_episode, self.canvas_size, self.generator = float(share), int(per_episode), canvas_size, generator
        self.pool = ReplayBuffer(storage=LazyTensorStorage(int(capacity)))
        self.kept: TensorDict | None = None  # [num_envs, per_episode] states of the episodes under way
        self.seen = torch.zeros(num_envs, dtype=torch.int64)  # candidate states met in each episode so far
        self.restarted = 0

    def add(self, data: TensorDictBase) -> None:
        """Take a collector batch ``[B, T]``: sample its candidate states, pool those of failed episodes."""
        after = data["next"].select(*RESTART_KEYS, "reference", "done").cpu()
        inked = (after["canvas"] != data["canvas"].cpu()).any(-1)
        done = after["done"].squeeze(-1)
        if self.kept is None:
            first = after[:, 0].select(*RESTART_KEYS)
            self.kept = first.unsqueeze(1).expand(len(first), self.per_episode).clone().zero_()
        envs = torch.arange(len(self.seen))
        for t in range(data.shape[1]):
            candidate = inked[:, t] & ~done[:, t]  # a restart needs moves left
            self.seen += candidate
            # Algorithm R: the n-th candidate fills slot n - 1 while slots are free, else replaces slot j < k
            # with j uniform in [0, n).
            drawn = (torch.rand(len(envs), generator=self.generator) * self.seen).long()
            slot = torch.where(self.seen <= self.per_episode, self.seen - 1, drawn)
            take = candidate & (slot < self.per_episode)
            if take.any():
                self.kept[envs[take], slot[take]] = after[:, t].select(*RESTART_KEYS)[take]
            if done[:, t].any():
                ended = done[:, t]
                final = after[:, t][ended]
                failed = unfinished(canvas.unpack_canvas(final["canvas"], self.canvas_size),
                                    canvas.unpack_canvas(final["reference"], self.canvas_size))
                kept, counts = self.kept[ended][failed], self.seen[ended][failed].clamp(max=self.per_episode)
                slots = torch.arange(self.per_episode).expand(len(kept), -1) < counts.unsqueeze(1)
                if slots.any():
                    self.pool.extend(kept[slots])
                self.seen[ended] = 0

    def __call__(self, reset: torch.Tensor) -> tuple[torch.Tensor, TensorDict] | None:
        """The env's reset hook: which of the resetting environments (bool ``[B]``) restart, and from what."""
        if len(self.pool) == 0:
            return None
        where = reset.cpu() & (torch.rand(len(reset), generator=self.generator) < self.share)
        if not where.any():
            return None
        self.restarted += int(where.sum())
        return where, self.pool.sample(int(where.sum()))

    def state_dict(self) -> dict:
        """The pooled states (a plain dict of tensors) and the restart count, for a checkpoint."""
        return {"states": self.pool[:].to_dict() if len(self.pool) else {}, "restarts": self.restarted}

    def load_state_dict(self, state: dict) -> None:
        """Inverse of :meth:`state_dict`; a pool resumed at a smaller ``capacity`` keeps the latest states."""
        if state["states"]:
            states = TensorDict(state["states"], batch_size=[len(state["states"]["step_count"])])
            self.pool.extend(states[-self.pool.storage.max_size:])
        self.restarted = state["restarts"]


def guide_horizon(cfg: DictConfig, frames: int) -> int:
    """The guide's largest horizon after ``frames`` strokes: linear from ``horizon`` to ``horizon_end``."""
    return round(annealed(cfg, cfg.dqn.guide.horizon, cfg.dqn.guide.horizon_end, frames))


def uses_guide(cfg: DictConfig) -> bool:
    """Whether the expert makes the first moves of any training episode (``dqn.guide``)."""
    return cfg.dqn.guide.horizon > 0 or cfg.dqn.guide.horizon_end > 0


def uses_expert(cfg: DictConfig) -> bool:
    """Whether any DQfD switch needs the closed-loop expert."""
    dqn = cfg.dqn
    calibrates_to_expert = dqn.calibration.enabled and dqn.calibration.source.value == "expert"
    expert_demonstrations = dqn.demonstrations.source is DemonstrationSource.expert and (
        dqn.demonstrations.share > 0 or calibrates_to_expert)
    return labels_agent_transitions(cfg) or expert_demonstrations or uses_guide(cfg)


@torch.no_grad()
def training_episodes(cfg: DictConfig, policy_for, env: SketchEnv, generator: torch.Generator) -> TensorDict:
    """``dqn.demonstrations.episodes`` whole episodes ``[E, T]`` on random training sketches, in the
    training environment (Theta rewards included), of the policy ``policy_for(episode_env)`` returns."""
    count = int(cfg.dqn.demonstrations.episodes)
    indices = torch.randint(len(env.references), (count,), generator=generator)
    episode_env = make_env(cfg, env.references, env.theta, env.device, int(cfg.seed), count)
    start = episode_env.reset(TensorDict(reference_index=indices.to(env.device), batch_size=[count], device=env.device))
    return episode_env.rollout(env.total_strokes, policy_for(episode_env), auto_reset=False, tensordict=start)


def demonstrations(cfg: DictConfig, expert: SketchExpert | None, actor, env: SketchEnv,
                   generator: torch.Generator) -> tuple[TensorDict, dict[str, float]]:
    """Demonstration episodes ``[E, T]`` (:func:`training_episodes`) with ``"expert_action"``, of the
    expert or of the starting ``actor`` improved by its own rollouts (``dqn.demonstrations.source``),
    and what they measured."""
    source = cfg.dqn.demonstrations.source
    if source is DemonstrationSource.expert:
        episodes = training_episodes(cfg, lambda _: expert_policy(expert), env, generator)
        episodes["expert_action"] = episodes["action"]
        return episodes, {}
    lookahead = {}

    def improved(episode_env: SketchEnv) -> RolloutLookahead:
        lookahead["policy"] = RolloutLookahead(
            actor, episode_env, lambda size: make_env(cfg, env.references, env.theta, env.device, int(cfg.seed), size),
            int(cfg.dqn.demonstrations.candidates))
        return lookahead["policy"]

    actor.eval()
    started = time.perf_counter()
    episodes = training_episodes(cfg, improved, env, generator)
    actor.train()
    episodes["expert_action"] = episodes["action"]
    return episodes, {"demonstrations/changed_moves": lookahead["policy"].changed_moves / episodes.numel(),
                      "demonstrations/final_similarity": float(episodes["next", "similarity"][:, -1].mean()),
                      "demonstrations/seconds": time.perf_counter() - started}


def margin_labels(cfg: DictConfig, demos: TensorDict) -> torch.Tensor:
    """The actions the margin teaches on the demonstrations: the action made, or with
    ``dqn.demonstrations.min_return_gain`` the lookahead's :func:`~torchrl_sketch.training.lookahead.decisive_labels`."""
    return decisive_labels(demos, float(cfg.dqn.demonstrations.min_return_gain))


def episode_settings(config: dict) -> dict:
    """What a run's demonstration episodes depend on, from its resolved ``config``: runs that agree on it
    can share their ``demonstrations.pt`` (the seed only picks which sketches are drawn)."""
    env = {key: value for key, value in config["env"].items() if key not in ("seed", "device")}
    demos = config["dqn"]["demonstrations"]
    return {"data": config["data"], "model": config["model"], "env": env,
            "source": demos["source"], "candidates": demos["candidates"]}


def save_demonstrations(path: Path, cfg: DictConfig, episodes: TensorDict) -> None:
    """Keep a run's demonstration episodes, so that a resumed run and later runs need not rebuild them."""
    save_checkpoint(path, {"episodes": episodes.cpu().to_dict(), "batch_size": list(episodes.batch_size),
                           "config": to_container(cfg)})


def load_demonstrations(cfg: DictConfig, paths: list[Path], device: torch.device) -> TensorDict:
    """The demonstration episodes saved by earlier runs (:func:`save_demonstrations`), joined; each file
    must have been made with this run's :func:`episode_settings`."""
    mine, parts = episode_settings(to_container(cfg)), []
    min_gain = float(cfg.dqn.demonstrations.min_return_gain)
    for path in paths:
        state = load_checkpoint(path, device)
        theirs = episode_settings(state["config"])
        for key in mine:
            if theirs[key] != mine[key]:
                raise ValueError(f"{path}: its demonstrations were made with {key}={theirs[key]}, but this run has "
                                 f"{key}={mine[key]}; expected the same (dqn.demonstrations.files)")
        require_gains(state["episodes"], min_gain, path)
        parts.append(TensorDict(state["episodes"], batch_size=state["batch_size"], device=device))
    shared = set.intersection(*(set(part.keys(include_nested=True, leaves_only=True)) for part in parts))
    return torch.cat([part.select(*shared) for part in parts])  # older files lack the lookahead's gain


def greedy_episodes(cfg: DictConfig, actor, env: SketchEnv, generator: torch.Generator) -> TensorDict:
    """:func:`training_episodes` of the greedy agent (``actor`` in eval mode meanwhile)."""
    actor.eval()
    episodes = training_episodes(cfg, lambda _: actor, env, generator)
    actor.train()
    return episodes


def fit_state_value_to_returns(cfg: DictConfig, loss_module: DQfDLoss, value_actor, agent_episodes: TensorDict,
                               demonstrations: TensorDict | None, generator: torch.Generator) -> dict[str, float]:
    """:func:`~torchrl_sketch.training.dqfd.fit_state_value` on the greedy agent's own episodes of
    training sketches (what TD will mostly see), plus the demonstrations when there are any."""
    keys = (*OBSERVATION_KEYS, "action", ("next", "reward"))
    episodes = agent_episodes.select(*keys)
    if demonstrations is not None:
        episodes = torch.cat([episodes, demonstrations.select(*keys)])
    returns = monte_carlo_returns(episodes["next", "reward"].squeeze(-1), float(cfg.dqn.gamma)).reshape(-1)
    value = cfg.dqn.state_value
    return fit_state_value(loss_module.state_value, value_actor, episodes.reshape(-1).select(*OBSERVATION_KEYS, "action"),
                           returns, steps=int(value.fit_steps), batch_size=int(cfg.dqn.batch_size),
                           lr=float(value.fit_lr), generator=generator)


def run_dqn(cfg: DictConfig, run_dir: Path, pretrained: Path | None, classifier_path: Path) -> Path:
    """Train with Double-DQN from ``pretrained`` and return the final checkpoint's path."""
    # As pre-training does: exploration, replay sampling and the environments' seeds then depend on the
    # seed alone, not on what drew random numbers in this process before the stage (a resume restores the state).
    torch.manual_seed(int(cfg.seed))
    dqn, device = cfg.dqn, torch.device(cfg.device)
    checkpoint_path = run_dir / CHECKPOINT
    references, categories, drawings = training_references(cfg)
    references = references.to(device)

    # ---- model: the pre-trained Q-network, then epsilon-greedy exploration around it
    avoid_revisits = bool(cfg.model.avoid_revisits)
    network = starting_network(cfg, pretrained, device)
    freeze_untrained_layers(network.qnet, dqn.trained_layers)
    # Two actors over one network: the agent (its argmax follows "action_mask" with model.avoid_revisits)
    # and the loss's, which reads every action's Q-value.
    actor, value_actor = qvalue_actor_of(network, avoid_revisits), qvalue_actor_of(network, False)
    make_env_fn = _EnvFactory(cfg, references, categories, classifier_path, cfg.seed, int(cfg.collector.num_envs))
    env = make_env_fn()
    exploration = EGreedyModule(env.action_spec, eps_init=dqn.epsilon, eps_end=dqn.epsilon, annealing_num_steps=1,
                                action_mask_key="action_mask" if avoid_revisits else None)
    expert = make_expert(cfg, references, drawings) if uses_expert(cfg) else None
    generator = torch.Generator().manual_seed(int(cfg.seed))
    guide = GuidedStart(expert, guide_horizon(cfg, 0), generator) if uses_guide(cfg) else None
    policy = TensorDictSequential(actor, exploration, *([guide] if guide is not None else []))
    failed_states = None
    if dqn.restart.share > 0:
        failed_states = FailedStates(dqn.restart.share, dqn.restart.per_episode, dqn.restart.capacity, env.batch_size[0],
                                     env.canvas_size, generator)
        env.restarts = failed_states

    # ---- loss, target network (synced every target_update strokes) and optimiser
    loss_module = make_loss(cfg, value_actor, env.action_spec)
    hard_update = HardUpdate(loss_module, value_network_update_interval=0)  # every step() syncs
    optimizer = make_optimizer(cfg, loss_module)

    def sync_targets() -> None:
        hard_update.step()
        if isinstance(loss_module, DQfDLoss):
            loss_module.sync_state_value()

    # ---- replay: the agent's transitions; the expert's in their own buffer, sampled at a fixed share
    prioritized = bool(dqn.prioritized.enabled)
    buffer = make_replay_buffer(cfg, int(dqn.buffer_size), device, prioritized)
    demo_share = round(float(dqn.demonstrations.share) * int(dqn.batch_size))
    # ---- self-imitation: the agent's finished episodes with their returns, a share of every batch
    own_share = round(float(dqn.self_imitation.share) * int(dqn.batch_size))
    finished_episodes = FinishedEpisodes(float(dqn.gamma)) if own_share else None
    own_buffer = ReplayBuffer(storage=LazyTensorStorage(int(dqn.buffer_size), device=device)) if own_share else None
    logger = make_logger(cfg, run_dir, "dqn")
    resuming = bool(cfg.resume) and checkpoint_path.is_file()
    calibrate = bool(dqn.calibration.enabled) and not resuming  # a resumed Q-head is calibrated already
    to_expert = dqn.calibration.source.value == "expert"
    demo_buffer, demos = None, None
    if demo_share > 0 or (calibrate and to_expert):
        demos_path = run_dir / DEMONSTRATIONS
        saved = [demos_path] if resuming and demos_path.is_file() else [Path(file) for file in dqn.demonstrations.files]
        if saved:
            demos = load_demonstrations(cfg, saved, device)
        else:
            demos, measured = demonstrations(cfg, expert, actor, env, generator)
            log_metrics(logger, measured, 0)
        if saved != [demos_path]:  # kept for a resume (a new run in an old directory replaces the old ones)
            save_demonstrations(demos_path, cfg, demos)
        demos["expert_action"] = margin_labels(cfg, demos)
        if demo_share > 0:
            demo_buffer = make_replay_buffer(cfg, demos.numel(), device)
            demo_buffer.extend(demos)

    # ---- resume, or calibrate the Q-head before the first TD step
    frames, updates, syncs, history, best = 0, 0, 0, [], -float("inf")
    if resuming:
        state = load_checkpoint(checkpoint_path, device)
        loss_module.load_state_dict(state["loss"])
        optimizer.load_state_dict(state["optimizer"])
        load_replay_state(buffer, state["buffer"])
        if own_buffer is not None and "self_imitation_buffer" in state:  # absent: switched on at this resume
            own_buffer.load_state_dict(state["self_imitation_buffer"])
        if failed_states is not None and "restart_pool" in state:  # absent: switched on at this resume
            failed_states.load_state_dict(state["restart_pool"])
        frames, updates, syncs, history = state["frames"], state["updates"], state["syncs"], state["history"]
        best = state["best_similarity"]
        torch.set_rng_state(state["rng"])
        generator.set_state(state["generator"])
        print(f"resumed {checkpoint_path} at {frames} frames, {updates} updates")
    else:
        agent_episodes = None  # the greedy agent's own, rolled out once for whichever fit needs them
        if calibrate:
            if not to_expert:
                agent_episodes = greedy_episodes(cfg, actor, env, generator)
            episodes = demos if to_expert else agent_episodes
            returns = monte_carlo_returns(episodes["next", "reward"].squeeze(-1), float(dqn.gamma)).reshape(-1)
            log_metrics(logger, calibrate_value_offset(actor.module[0].module, episodes.reshape(-1), returns,
                                                       float(dqn.calibration.ridge)), 0)
        if dqn.state_value.enabled and dqn.state_value.fit_steps > 0:
            if agent_episodes is None:
                agent_episodes = greedy_episodes(cfg, actor, env, generator)
            log_metrics(logger, fit_state_value_to_returns(cfg, loss_module, value_actor, agent_episodes, demos,
                                                           generator), 0)
        if isinstance(loss_module, DQfDLoss):
            loss_module.set_anchor()
        sync_targets()
    eval_references = evaluation_references(cfg, int(dqn.eval.sketches_per_category),
                                            int(dqn.eval.placements)).to(device)

    best_path = run_dir / BEST_CHECKPOINT

    def evaluate() -> None:
        nonlocal best
        actor.eval()
        row = greedy_similarity(cfg, actor, eval_references, int(env.total_strokes))
        actor.train()
        history.append({"strokes": frames, "updates": updates, **row})
        log_metrics(logger, row, frames)
        if dqn.eval.keep_best and row["eval/similarity"] > best:
            best = row["eval/similarity"]
            save_checkpoint(best_path, {**agent_state(actor), "frames": frames, "updates": updates,
                                        "history": history, "categories": categories, "config": to_container(cfg)})

    def checkpoint() -> None:
        save_checkpoint(checkpoint_path, {
            **agent_state(actor), "loss": loss_module.state_dict(), "optimizer": optimizer.state_dict(),
            "buffer": replay_state(buffer), "frames": frames, "updates": updates, "syncs": syncs, "history": history,
            **({"self_imitation_buffer": own_buffer.state_dict()} if own_buffer is not None else {}),
            **({"restart_pool": failed_states.state_dict()} if failed_states is not None else {}),
            "best_similarity": best, "rng": torch.get_rng_state(), "generator": generator.get_state(),
            "categories": categories, "config": to_container(cfg),
        })

    if not history:
        evaluate()
    remaining = dqn.max_total_strokes - frames
    if remaining <= 0:
        return chosen_agent(cfg, run_dir)
    if guide is not None:  # a resumed run goes on where its schedule was
        guide.horizon = guide_horizon(cfg, frames)
    workers = cfg.collector.num_workers
    collector = Collector(
        create_env_fn=make_env_fn if workers else env,
        policy=policy,
        frames_per_batch=cfg.collector.frames_per_batch,
        total_frames=remaining - remaining % cfg.collector.frames_per_batch,
        init_random_frames=max(cfg.collector.init_random_frames - frames, 0),
        num_collectors=workers or None,
        backend_options={"num_threads": 1} if workers else None,
        device=device,
    )
    collector.set_seed(cfg.seed + frames)

    progress = tqdm.tqdm(total=dqn.max_total_strokes, initial=frames, desc="double-dqn", unit="stroke")
    # a resumed run evaluates where the uninterrupted one would: eval.interval after the last evaluation
    last_checkpoint, last_eval, start, start_frames = updates, history[-1]["strokes"], time.perf_counter(), frames
    labelled = labels_agent_transitions(cfg)
    loss_rows = LossRows(uses_margin(cfg), own_share > 0, prioritized)
    for batch_index, data in enumerate(collector):
        if labelled:
            data["expert_action"] = expert(*(data[key] for key in EXPERT_IN_KEYS)).reshape(data.shape)
        buffer.extend(data)
        if finished_episodes is not None and (finished := finished_episodes.add(data)) is not None:
            own_buffer.extend(finished)
        if failed_states is not None:
            failed_states.add(data)
        frames += data.numel()
        progress.update(data.numel())
        if guide is not None:
            guide.horizon = guide_horizon(cfg, frames)

        losses = []
        if frames >= dqn.warmup_frames:
            agent_weight = agent_margin_weight(cfg, frames)
            if prioritized:
                buffer.sampler.beta = importance_beta(cfg, frames)
            own = own_share if own_buffer is not None and len(own_buffer) else 0
            for _ in range(dqn.updates_per_batch):
                drawn = buffer.sample(int(dqn.batch_size) - demo_share - own)
                parts = [loss_rows(drawn, agent_weight, labelled, 0.0)]  # the agent's fresh rows lead the batch
                if own:
                    parts.append(loss_rows(own_buffer.sample(own), 0.0, False, float(dqn.self_imitation.weight)))
                if demo_buffer is not None:
                    parts.append(loss_rows(demo_buffer.sample(demo_share), float(dqn.margin.weight), True, 0.0))
                sample = torch.cat(parts).to(device)
                if dqn.max_shift:
                    sample = translated_at_random(sample, int(dqn.max_shift), generator, env.canvas_size)
                loss = loss_module(sample)
                optimizer.zero_grad(set_to_none=True)
                loss["loss"].backward()
                optimizer.step()
                if prioritized:  # the agent's rows lead the batch
                    drawn["td_error"] = sample["td_error"][: drawn.numel()].to(drawn.device)
                    buffer.update_tensordict_priority(drawn)
                losses.append(loss.detach())
                updates += 1
        while syncs < frames // dqn.target_update:  # the paper counts the target period in strokes
            sync_targets()
            syncs += 1
        collector.update_policy_weights_()

        if batch_index % cfg.logger.log_interval == 0:
            episode_end = data["next", "done"].squeeze(-1)
            metrics = {
                "train/reward": data["next", "reward"].mean().item(),
                "train/q_value": data["chosen_action_value"].mean().item(),
                "time/strokes_per_s": (frames - start_frames) / (time.perf_counter() - start),
                "time/updates": updates,
                "time/target_syncs": syncs,
            }
            if labelled:
                metrics["train/agent_margin_weight"] = agent_margin_weight(cfg, frames)
            if guide is not None:
                metrics["train/guide_horizon"] = guide.horizon
            if failed_states is not None:
                metrics["train/restart_pool"] = len(failed_states.pool)
                metrics["train/restarts"] = failed_states.restarted
            for key in losses[0].keys() if losses else ():
                metrics[f"train/{key}"] = torch.stack([loss[key] for loss in losses]).mean().item()
            if episode_end.any():
                metrics["train/final_similarity"] = data["next", "similarity"][episode_end].mean().item()
            log_metrics(logger, metrics, frames)
        if frames - last_eval >= dqn.eval.interval:
            evaluate()
            last_eval = frames
        if updates - last_checkpoint >= dqn.checkpoint_interval:
            checkpoint()
            last_checkpoint = updates
    collector.shutdown()
    progress.close()
    evaluate()
    checkpoint()
    return chosen_agent(cfg, run_dir)


def chosen_agent(cfg: DictConfig, run_dir: Path) -> Path:
    """The trained agent: the best validation checkpoint with ``dqn.eval.keep_best``, else the last."""
    return run_dir / (BEST_CHECKPOINT if cfg.dqn.eval.keep_best else CHECKPOINT)


class LossRows:
    """What the loss reads of replayed transitions, the same keys for every part of a batch.

    ``loss_rows(sample, margin_weight, labelled, bound_weight)``: the loss's keys of ``sample``; with the
    margin term on, its ``"margin_weight"`` and ``"expert_action"`` (-1 where it has no label); with
    self-imitation on, its ``"return_bound"`` (0 without) and ``"return_bound_weight"``; with
    prioritized replay, its ``"priority_weight"`` (1 for a part drawn uniformly).
    """

    def __init__(self, margin: bool, self_imitation: bool, prioritized: bool) -> None:
        self.margin, self.self_imitation, self.prioritized = margin, self_imitation, prioritized

    def __call__(self, sample: TensorDict, margin_weight: float, labelled: bool, bound_weight: float) -> TensorDict:
        out, shape, device = sample.select(*LOSS_KEYS), sample.shape, sample.device
        if self.margin:
            out["expert_action"] = sample["expert_action"] if labelled else torch.full_like(sample["action"], -1)
            out["margin_weight"] = torch.full(shape, margin_weight, device=device)
        if self.self_imitation:
            out["return_bound"] = sample["return_bound"] if bound_weight > 0 else torch.zeros(shape, device=device)
            out["return_bound_weight"] = torch.full(shape, bound_weight, device=device)
        if self.prioritized:
            out["priority_weight"] = sample.get("priority_weight", torch.ones(shape, device=device))
        return out
