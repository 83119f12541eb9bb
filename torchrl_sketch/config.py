"""Config schemas: the type and allowed values of every setting, checked when Hydra composes a config.

The values themselves live once, in ``conf/*.yaml``; the dataclasses here carry no defaults (every
field is ``MISSING``), so they cannot disagree with the YAML. Each YAML group file starts with
``defaults: [schema, _self_]`` and each entry point's primary config with ``defaults: [<entry>_schema,
...]``, which makes Hydra type-check every value and override while composing: ``pretrain.source=foo``
or ``data.train_size=abc`` fail before any code runs, naming the key, the value and what is allowed.

Checks that a type cannot express (ranges, one setting against another) are in :func:`validate`,
which every entry point calls on the composed config before it loads any data.

Importing this module registers the schemas in Hydra's ``ConfigStore``; the entry points import it,
and so does any script that composes the project's configs itself.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import torch
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf


class ConfigError(ValueError):
    """A composed config holds a value outside what its key allows."""


# ------------------------------------------------------------------------------------ choices
class PretrainSource(str, Enum):
    """Where pre-training's (observation, action) pairs come from."""

    random_strokes = "random_strokes"  # the paper: canvases of random agent moves
    expert = "expert"                  # the closed-loop expert redrawing the train sketches
    dagger = "dagger"                  # DAgger: the learner's own states, labelled by the expert


class LossFunction(str, Enum):
    """TD error penalty of ``DQNLoss``."""

    l1 = "l1"
    l2 = "l2"
    smooth_l1 = "smooth_l1"


class TrainedLayers(str, Enum):
    """Which of the Q-network's layers the Double-DQN stage updates (the rest keep their pre-trained weights)."""

    all = "all"    # every layer (the paper)
    fc = "fc"      # the fully connected layers; both convolution streams frozen
    head = "head"  # the last, affine layer alone: a linear Q-function of the pre-trained features


class DemonstrationSource(str, Enum):
    """Who acts in the Double-DQN stage's demonstrations (training/dqn.py, training/lookahead.py)."""

    expert = "expert"        # the closed-loop expert, which knows the reference's strokes
    lookahead = "lookahead"  # the starting agent, each move the best of its top candidates by a rollout of itself


class CalibrationSource(str, Enum):
    """Whose Monte-Carlo returns the Q-head is calibrated to before TD learning (training/dqfd.py)."""

    expert = "expert"  # Q(s, a_E) = the expert's return on its own demonstrations
    agent = "agent"    # Q(s, a) = the greedy agent's return on its own episodes: the values TD will see


class Precision(str, Enum):
    """Number format of the networks in training (torchrl_sketch/precision.py)."""

    auto = "auto"  # bf16 autocast where the hardware has native bf16, else fp32
    fp32 = "fp32"
    bf16 = "bf16"


class LoggerBackend(str, Enum):
    """TorchRL logger behind the metrics (``logger.backend=null``: none)."""

    csv = "csv"
    tensorboard = "tensorboard"


# ------------------------------------------------------------------------------------- groups
@dataclass
class DataConfig:
    root: str | None = MISSING
    train_categories: Any = MISSING  # a list of names | "all" (expanded in validate)
    test_categories: list[str] = MISSING
    test_fraction: float = MISSING
    val_fraction: float = MISSING
    train_size: int = MISSING
    seed: int = MISSING
    limit_per_category: int | None = MISSING
    canvas_size: int = MISSING
    margin: int = MISSING


@dataclass
class EnvConfig:
    _target_: str = MISSING
    device: str = MISSING
    pixel_strokes: int = MISSING
    total_strokes: int = MISSING
    similarity_scale: float = MISSING
    step_penalty: float = MISSING
    slow_threshold: int = MISSING
    canvas_size: int = MISSING
    seed: int = MISSING
    carry_keys: list[str] = MISSING


@dataclass
class ModelConfig:
    hidden_activation: bool = MISSING
    local_reference: bool = MISSING
    remaining_ink: bool = MISSING
    coordinates: bool = MISSING
    time_features: bool = MISSING
    avoid_revisits: bool = MISSING
    compile: bool = MISSING


@dataclass
class ClassifierModelConfig:
    channels: list[int] = MISSING
    dropout: float = MISSING
    input_pool: int = MISSING
    first_kernel: int = MISSING
    first_stride: int = MISSING


@dataclass
class ClassifierTrainConfig:
    steps: int = MISSING
    batch_size: int = MISSING
    lr: float = MISSING
    weight_decay: float = MISSING
    log_interval: int = MISSING


@dataclass
class ClassifierAugmentConfig:
    truncate_prob: float = MISSING
    stroke_prefix_prob: float = MISSING
    max_shift: int = MISSING
    empty_prob: float = MISSING
    stroke_dropout: float = MISSING
    stroke_jitter: int = MISSING
    max_scale: float = MISSING
    max_rotation_deg: float = MISSING


@dataclass
class ClassifierEvalConfig:
    batch_size: int = MISSING
    prefix_fraction: float = MISSING


@dataclass
class ClassifierConfig:
    categories: Any = MISSING  # "paper" | "all" | a list of names (checked in validate)
    max_per_category: int | None = MISSING
    test_fraction: float = MISSING
    checkpoint: str | None = MISSING
    model: ClassifierModelConfig = MISSING
    train: ClassifierTrainConfig = MISSING
    augment: ClassifierAugmentConfig = MISSING
    eval: ClassifierEvalConfig = MISSING


@dataclass
class StrokeStyleConfig:
    lift_probability: float = MISSING
    turn_probability: float = MISSING
    long_move_bias: float = MISSING


@dataclass
class PretrainEvalConfig:
    interval: int = MISSING
    heldout_references: int = MISSING
    sketches_per_category: int = MISSING
    placements: int = MISSING


@dataclass
class DaggerRefineConfig:
    runs: int = MISSING
    iterations: int = MISSING
    epochs: int = MISSING
    lr: float = MISSING
    lr_end: float = MISSING


@dataclass
class DaggerConfig:
    iterations: int = MISSING
    rollouts_per_iteration: int = MISSING
    beta_start: float = MISSING
    beta_decay: float = MISSING
    dataset_cap: int = MISSING
    refine: DaggerRefineConfig = MISSING


@dataclass
class PretrainConfig:
    source: PretrainSource = MISSING
    init: str | None = MISSING
    epochs: int = MISSING
    batch_size: int = MISSING
    lr: float = MISSING
    lr_end: float = MISSING
    max_strokes: int = MISSING
    total_strokes: int = MISSING
    references_per_refresh: int = MISSING
    refresh_every: int = MISSING
    style: StrokeStyleConfig = MISSING
    max_shift: int = MISSING
    log_interval: int = MISSING
    checkpoint_interval: int = MISSING
    progress: bool = MISSING
    eval: PretrainEvalConfig = MISSING
    dagger: DaggerConfig = MISSING


@dataclass
class ExpertConfig:
    min_gain: int = MISSING


@dataclass
class MarginConfig:
    weight: float = MISSING
    agent_weight: float = MISSING
    agent_weight_end: float = MISSING
    margin: float = MISSING


@dataclass
class DemonstrationsConfig:
    share: float = MISSING
    episodes: int = MISSING
    source: DemonstrationSource = MISSING
    candidates: int = MISSING
    files: list[str] = MISSING
    min_return_gain: float = MISSING


@dataclass
class CalibrationConfig:
    enabled: bool = MISSING
    source: CalibrationSource = MISSING
    ridge: float = MISSING


@dataclass
class StateValueConfig:
    enabled: bool = MISSING
    hidden: int = MISSING
    lr: float = MISSING
    fit_steps: int = MISSING
    fit_lr: float = MISSING


@dataclass
class PrioritizedReplayConfig:
    enabled: bool = MISSING
    alpha: float = MISSING
    beta: float = MISSING
    beta_end: float = MISSING


@dataclass
class SelfImitationConfig:
    share: float = MISSING
    weight: float = MISSING


@dataclass
class MunchausenConfig:
    alpha: float = MISSING
    tau: float = MISSING
    clip: float = MISSING


@dataclass
class GuideConfig:
    horizon: int = MISSING
    horizon_end: int = MISSING


@dataclass
class RestartConfig:
    share: float = MISSING
    per_episode: int = MISSING
    capacity: int = MISSING


@dataclass
class DQNEvalConfig:
    interval: int = MISSING
    sketches_per_category: int = MISSING
    placements: int = MISSING
    keep_best: bool = MISSING


@dataclass
class DQNConfig:
    pixel_strokes: int = MISSING
    total_strokes: int = MISSING
    max_total_strokes: int = MISSING
    gamma: float = MISSING
    epsilon: float = MISSING
    buffer_size: int = MISSING
    batch_size: int = MISSING
    target_update: int = MISSING
    warmup_frames: int = MISSING
    loss_function: LossFunction = MISSING
    td_weight: float = MISSING
    anchor_weight: float = MISSING
    trained_layers: TrainedLayers = MISSING
    updates_per_batch: int = MISSING
    n_steps: int = MISSING
    margin: MarginConfig = MISSING
    demonstrations: DemonstrationsConfig = MISSING
    calibration: CalibrationConfig = MISSING
    state_value: StateValueConfig = MISSING
    prioritized: PrioritizedReplayConfig = MISSING
    self_imitation: SelfImitationConfig = MISSING
    munchausen: MunchausenConfig = MISSING
    guide: GuideConfig = MISSING
    restart: RestartConfig = MISSING
    max_shift: int = MISSING
    checkpoint_interval: int = MISSING
    eval: DQNEvalConfig = MISSING


@dataclass
class EvalConfig:
    categories: Any = MISSING  # null (the paper's 13) | "all" | a list of names (checked in validate)
    per_category: int = MISSING
    figures: bool = MISSING
    lookahead_candidates: int = MISSING
    lookahead_moves: int | None = MISSING


# -------------------------------------------------------------------------- entry-point roots
@dataclass
class LoggerConfig:
    backend: LoggerBackend | None = MISSING


@dataclass
class TrainLoggerConfig(LoggerConfig):
    log_interval: int = MISSING


@dataclass
class StagesConfig:
    classifier: str | None = MISSING
    pretrain: str | None = MISSING
    dqn: bool = MISSING
    evaluate: bool = MISSING


@dataclass
class OptimConfig:
    lr: float = MISSING


@dataclass
class CollectorConfig:
    num_envs: int = MISSING
    frames_per_batch: int = MISSING
    init_random_frames: int = MISSING
    num_workers: int = MISSING


@dataclass
class RunConfig:
    """Keys every training and evaluation entry point has."""

    seed: int = MISSING
    device: str = MISSING
    threads: int = MISSING


@dataclass
class TrainClassifierRoot(RunConfig):
    data: DataConfig = MISSING
    classifier: ClassifierConfig = MISSING


@dataclass
class PretrainRoot(RunConfig):
    data: DataConfig = MISSING
    env: EnvConfig = MISSING
    model: ModelConfig = MISSING
    expert: ExpertConfig = MISSING
    pretrain: PretrainConfig = MISSING
    dqn: DQNConfig = MISSING
    precision: Precision = MISSING
    resume: bool = MISSING
    logger: LoggerConfig = MISSING


@dataclass
class TrainRoot(PretrainRoot):
    classifier: ClassifierConfig = MISSING
    eval: EvalConfig = MISSING
    stages: StagesConfig = MISSING
    optim: OptimConfig = MISSING
    collector: CollectorConfig = MISSING
    logger: TrainLoggerConfig = MISSING


@dataclass
class EvaluateRoot(RunConfig):
    data: DataConfig = MISSING
    env: EnvConfig = MISSING
    dqn: DQNConfig = MISSING
    classifier: ClassifierConfig = MISSING
    expert: ExpertConfig = MISSING
    eval: EvalConfig = MISSING
    checkpoint: str | None = MISSING
    pretrained: str | None = MISSING


@dataclass
class ServeClassifierConfig:
    checkpoint: str = MISSING


@dataclass
class ServeLimitsConfig:
    max_body_bytes: int = MISSING
    max_strokes: int = MISSING
    max_points: int = MISSING
    max_abs_coordinate: float = MISSING


@dataclass
class ServeBatchingConfig:
    max_batch: int = MISSING
    quiet_ms: float = MISSING
    max_wait_ms: float = MISSING
    max_pending: int = MISSING


@dataclass
class ServeBatchingGroups:
    redraw: ServeBatchingConfig = MISSING
    classify: ServeBatchingConfig = MISSING


@dataclass
class ServeJobsConfig:
    robot: str = MISSING  # a conf/robot/<name>.yaml (checked in validate)
    arm: str = MISSING    # a conf/arm/<name>.yaml (checked in validate)
    overrides: list[str] = MISSING
    max_jobs: int = MISSING
    timeout_s: float = MISSING
    keep: int = MISSING


@dataclass
class ServeRoot(RunConfig):
    host: str = MISSING
    port: int = MISSING
    checkpoint: str = MISSING
    classifier: ServeClassifierConfig = MISSING
    max_moves: int = MISSING
    lookahead_candidates: int = MISSING
    lookahead_moves: int | None = MISSING
    guesses: int = MISSING
    bf16: bool = MISSING
    limits: ServeLimitsConfig = MISSING
    batching: ServeBatchingGroups = MISSING
    jobs: ServeJobsConfig = MISSING


GROUP_SCHEMAS = {
    "data": DataConfig,
    "env": EnvConfig,
    "model": ModelConfig,
    "expert": ExpertConfig,
    "classifier": ClassifierConfig,
    "pretrain": PretrainConfig,
    "dqn": DQNConfig,
    "eval": EvalConfig,
}
ROOT_SCHEMAS = {
    "train_schema": TrainRoot,
    "pretrain_schema": PretrainRoot,
    "train_classifier_schema": TrainClassifierRoot,
    "evaluate_schema": EvaluateRoot,
    "serve_schema": ServeRoot,
}


def register_schemas() -> None:
    """Store every schema in Hydra's ``ConfigStore`` (``<group>/schema``, ``<entry>_schema``)."""
    store = ConfigStore.instance()
    for group, node in GROUP_SCHEMAS.items():
        store.store(group=group, name="schema", node=node)
    for name, node in ROOT_SCHEMAS.items():
        store.store(name=name, node=node)


register_schemas()

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


def compose_config(config_name: str, overrides: Sequence[str] = ()) -> DictConfig:
    """Compose ``conf/<config_name>.yaml`` with overrides, as the command line would, and validate it.

    For scripts, benchmarks and tests that need the project's settings without a Hydra entry point.
    """
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return validate(compose(config_name=config_name, overrides=list(overrides)))


# ------------------------------------------------------------------------------ value checks
def to_container(cfg: DictConfig) -> dict[str, Any]:
    """The resolved config as plain Python values (enums as strings): for JSON and checkpoints."""
    return OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)


def _check(errors: list[str], cfg: DictConfig, key: str, ok, expected: str) -> None:
    value = OmegaConf.select(cfg, key, default=None)
    if value is not None and not ok(value):
        errors.append(f"{key}={value!r}: expected {expected}")


def _positive(value) -> bool:
    return value > 0


def _non_negative(value) -> bool:
    return value >= 0


def _probability(value) -> bool:
    return 0.0 <= value <= 1.0


POSITIVE = (
    "threads", "data.train_size", "data.canvas_size", "env.total_strokes", "env.similarity_scale",
    "env.slow_threshold", "dqn.total_strokes", "dqn.max_total_strokes", "dqn.buffer_size", "dqn.batch_size",
    "dqn.target_update", "dqn.updates_per_batch", "dqn.checkpoint_interval", "dqn.n_steps", "dqn.eval.interval",
    "dqn.eval.sketches_per_category", "dqn.demonstrations.episodes", "dqn.demonstrations.candidates", "optim.lr", "dqn.state_value.hidden", "dqn.state_value.lr",
    "dqn.state_value.fit_lr", "dqn.munchausen.tau", "dqn.restart.per_episode", "dqn.restart.capacity",
    "pretrain.epochs", "pretrain.batch_size", "pretrain.lr", "pretrain.lr_end", "pretrain.max_strokes", "pretrain.total_strokes",
    "pretrain.references_per_refresh", "pretrain.refresh_every", "pretrain.log_interval",
    "pretrain.checkpoint_interval", "pretrain.eval.interval", "pretrain.eval.heldout_references",
    "pretrain.eval.sketches_per_category", "pretrain.dagger.iterations", "pretrain.dagger.rollouts_per_iteration",
    "pretrain.dagger.dataset_cap", "pretrain.dagger.refine.iterations", "pretrain.dagger.refine.epochs",
    "pretrain.dagger.refine.lr", "pretrain.dagger.refine.lr_end", "expert.min_gain", "collector.num_envs",
    "collector.frames_per_batch", "logger.log_interval", "eval.per_category", "eval.lookahead_candidates", "eval.lookahead_moves", "classifier.train.steps",
    "classifier.train.batch_size", "classifier.train.lr", "classifier.eval.batch_size",
    "data.limit_per_category", "classifier.max_per_category", "classifier.model.input_pool",
    "classifier.model.first_kernel", "classifier.model.first_stride",
    "max_moves", "lookahead_candidates", "lookahead_moves", "guesses", "limits.max_body_bytes", "limits.max_strokes", "limits.max_points",
    "limits.max_abs_coordinate", "batching.redraw.max_batch", "batching.redraw.max_pending",
    "batching.classify.max_batch", "batching.classify.max_pending", "jobs.max_jobs", "jobs.timeout_s",
    "jobs.keep",
)
NON_NEGATIVE = (
    "data.margin", "dqn.warmup_frames", "dqn.td_weight", "dqn.anchor_weight", "dqn.state_value.fit_steps", "dqn.margin.weight", "dqn.margin.agent_weight",
    "dqn.margin.agent_weight_end", "dqn.margin.margin", "dqn.calibration.ridge", "dqn.prioritized.alpha",
    "dqn.self_imitation.weight", "dqn.guide.horizon", "dqn.guide.horizon_end", "dqn.max_shift", "pretrain.max_shift", "env.step_penalty", "env.pixel_strokes", "dqn.pixel_strokes", "collector.init_random_frames",
    "collector.num_workers", "classifier.train.weight_decay", "classifier.augment.max_shift",
    "classifier.augment.stroke_jitter", "classifier.augment.max_scale", "classifier.augment.max_rotation_deg",
    "pretrain.style.long_move_bias", "pretrain.dagger.refine.runs", "batching.redraw.quiet_ms", "batching.redraw.max_wait_ms",
    "batching.classify.quiet_ms", "batching.classify.max_wait_ms",
)
PROBABILITIES = (
    "data.test_fraction", "data.val_fraction", "dqn.gamma", "dqn.epsilon", "dqn.demonstrations.share", "dqn.prioritized.beta",
    "dqn.prioritized.beta_end", "dqn.self_imitation.share", "dqn.munchausen.alpha", "dqn.restart.share", "classifier.test_fraction", "classifier.model.dropout",
    "classifier.augment.truncate_prob", "classifier.augment.stroke_prefix_prob", "classifier.augment.empty_prob",
    "classifier.augment.stroke_dropout",
    "classifier.eval.prefix_fraction", "pretrain.style.lift_probability", "pretrain.style.turn_probability",
    "pretrain.dagger.beta_start", "pretrain.dagger.beta_decay",
)


def validate(cfg: DictConfig) -> DictConfig:
    """Check ranges and cross-setting rules of a composed config; raise :class:`ConfigError` listing all.

    Called by every entry point first, so a bad override fails in a second, not after pre-training.
    """
    errors: list[str] = []
    for key in POSITIVE:
        _check(errors, cfg, key, _positive, "a number > 0")
    for key in NON_NEGATIVE:
        _check(errors, cfg, key, _non_negative, "a number >= 0")
    for key in PROBABILITIES:
        _check(errors, cfg, key, _probability, "a number in [0, 1]")
    _check(errors, cfg, "device", _is_device, "a torch device such as cpu or cuda")
    pixel, total = OmegaConf.select(cfg, "env.pixel_strokes"), OmegaConf.select(cfg, "env.total_strokes")
    if pixel is not None and total is not None and pixel > total:
        errors.append(f"env.pixel_strokes={pixel} > env.total_strokes={total} (from dqn.*): the pixel-reward steps "
                      "are the first part of an episode, so expected pixel_strokes <= total_strokes")
    refine_runs, source = OmegaConf.select(cfg, "pretrain.dagger.refine.runs"), OmegaConf.select(cfg, "pretrain.source")
    source = getattr(source, "value", source)
    if refine_runs and source is not None and source != PretrainSource.dagger.value:
        errors.append(f"pretrain.dagger.refine.runs={refine_runs} refines a DAgger network, but pretrain.source={source}: "
                      "expected pretrain.source=dagger or pretrain.dagger.refine.runs=0")
    shares = [OmegaConf.select(cfg, f"dqn.{group}.share") for group in ("demonstrations", "self_imitation")]
    if None not in shares and sum(shares) >= 1:
        errors.append(f"dqn.demonstrations.share={shares[0]} + dqn.self_imitation.share={shares[1]} >= 1: the rest of "
                      "every batch is the agent's fresh transitions, so expected the two shares to sum below 1")
    alpha, n_steps = OmegaConf.select(cfg, "dqn.munchausen.alpha"), OmegaConf.select(cfg, "dqn.n_steps")
    if alpha and n_steps is not None and n_steps != 1:
        errors.append(f"dqn.munchausen.alpha={alpha} with dqn.n_steps={n_steps}: the Munchausen term rewards the first "
                      "action of a one-step transition, so expected dqn.n_steps=1 or dqn.munchausen.alpha=0")
    total = OmegaConf.select(cfg, "dqn.total_strokes")
    for key in ("dqn.guide.horizon", "dqn.guide.horizon_end"):
        horizon = OmegaConf.select(cfg, key)
        if horizon is not None and total is not None and horizon >= total:
            errors.append(f"{key}={horizon}: the expert would make every move of a {total}-stroke episode "
                          f"(dqn.total_strokes), so expected a horizon below {total}")
    guided = any(OmegaConf.select(cfg, key) for key in ("dqn.guide.horizon", "dqn.guide.horizon_end"))
    workers = OmegaConf.select(cfg, "collector.num_workers")
    if guided and workers:
        errors.append(f"dqn.guide with collector.num_workers={workers}: the training loop lowers the guide's horizon "
                      "on the policy it holds, which worker processes only copy, so expected collector.num_workers=0")
    restart_share = OmegaConf.select(cfg, "dqn.restart.share")
    if restart_share == 1:
        errors.append("dqn.restart.share=1.0: no episode would start from a blank canvas once the pool holds a state, "
                      "so expected a share below 1")
    if restart_share:
        if workers:
            errors.append(f"dqn.restart.share={restart_share} with collector.num_workers={workers}: the failed states "
                          "are pooled by the training loop's own env, so expected collector.num_workers=0")
        blank_start = "the guide draws its switch as an episode starts from a blank canvas"
        for key, why in (("dqn.self_imitation.share", "self-imitation needs episodes that start and end together"),
                         ("dqn.guide.horizon", blank_start), ("dqn.guide.horizon_end", blank_start)):
            if OmegaConf.select(cfg, key):
                errors.append(f"dqn.restart.share={restart_share} with {key}={OmegaConf.select(cfg, key)}: {why}, "
                              f"so expected {key}=0 or dqn.restart.share=0")
    clip = OmegaConf.select(cfg, "dqn.munchausen.clip")
    if clip is not None and clip > 0:
        errors.append(f"dqn.munchausen.clip={clip}: it is the lower clip of tau * log pi <= 0, so expected a number <= 0")
    min_return_gain = OmegaConf.select(cfg, "dqn.demonstrations.min_return_gain")
    if min_return_gain is not None and min_return_gain < 0:
        errors.append(f"dqn.demonstrations.min_return_gain={min_return_gain}: expected a return gain >= 0")
    source = OmegaConf.select(cfg, "dqn.demonstrations.source")
    if min_return_gain and source is not None and source != DemonstrationSource.lookahead:
        errors.append(f"dqn.demonstrations.min_return_gain={min_return_gain} with dqn.demonstrations.source="
                      f"{getattr(source, 'value', source)}: only the lookahead's moves have a return gain, so expected "
                      "source=lookahead or min_return_gain=0")
    for index, file in enumerate(OmegaConf.select(cfg, "dqn.demonstrations.files") or []):
        if not Path(file).is_file():
            errors.append(f"dqn.demonstrations.files[{index}]={file!r}: no such file; expected the "
                          "checkpoints/demonstrations.pt of an earlier Double-DQN run")
    from torchrl_sketch.data.references import PLACEMENTS

    margin = OmegaConf.select(cfg, "data.margin")
    for key in ("dqn.eval.placements", "pretrain.eval.placements"):
        placements = OmegaConf.select(cfg, key)
        if placements is not None and not 1 <= placements <= len(PLACEMENTS):
            errors.append(f"{key}={placements}: expected 1 to {len(PLACEMENTS)} placements within one pixel "
                          f"({', '.join(PLACEMENTS)}, in that order)")
        elif placements is not None and placements > 1 and margin is not None and margin < 1:
            errors.append(f"{key}={placements} with data.margin={margin}: a sketch moved one pixel would lose the "
                          "ink on the canvas edge, so expected data.margin >= 1 or placements=1")
    canvas_size = OmegaConf.select(cfg, "data.canvas_size")
    if canvas_size is not None and canvas_size < 36:
        errors.append(f"data.canvas_size={canvas_size}: the global network of Table 1 needs at least 36 pixels")
    categories = OmegaConf.select(cfg, "classifier.categories")
    if categories is not None and not (categories in ("paper", "all") or OmegaConf.is_list(categories)):
        errors.append(f"classifier.categories={categories!r}: expected 'paper', 'all' or a list of category names")
    categories = OmegaConf.select(cfg, "eval.categories")
    if categories is not None and not (categories == "all" or OmegaConf.is_list(categories)):
        errors.append(f"eval.categories={categories!r}: expected null (the paper's 13), 'all' or a list of category names")
    errors.extend(category_errors(cfg))
    errors.extend(robot_errors(cfg))
    errors.extend(plot_errors(cfg))
    _check(errors, cfg, "port", lambda port: 0 <= port <= 65535, "a TCP port in [0, 65535] (0: any free port)")
    for group in ("robot", "arm"):
        choice = OmegaConf.select(cfg, f"jobs.{group}")
        if choice is not None and choice not in group_options(group):
            errors.append(f"jobs.{group}={choice!r}: expected one of the {group} configs in conf/{group}: "
                          f"{', '.join(group_options(group))}")
    if errors:
        raise ConfigError("invalid config:\n  " + "\n  ".join(errors))
    return cfg


CATEGORY_KEYS = ("data.train_categories", "data.test_categories", "eval.categories", "classifier.categories")


def category_errors(cfg: DictConfig) -> list[str]:
    """Category names without a file under the data root, each listed with the names that have one.

    Expands ``data.train_categories=all`` in place into every category of the data root that is not
    one of ``data.test_categories`` (sorted), so the run records the list it trained on. Skipped
    when the data root does not exist (the first load then says so).
    """
    if OmegaConf.select(cfg, "data") is None:
        return []
    from torchrl_sketch.data.root import available_categories, resolve_root

    try:
        root = resolve_root(cfg.data.root)
    except FileNotFoundError:
        return []
    available = available_categories(root)
    errors = []
    train = OmegaConf.select(cfg, "data.train_categories")
    if train == "all":
        held_out = set(OmegaConf.select(cfg, "data.test_categories") or [])
        cfg.data.train_categories = [name for name in available if name not in held_out]
    elif not OmegaConf.is_list(train):
        errors.append(f"data.train_categories={train!r}: expected a list of category names or 'all'")
    train_names = OmegaConf.select(cfg, "data.train_categories")
    spec = OmegaConf.select(cfg, "classifier.categories")
    if OmegaConf.select(cfg, "stages") is not None and cfg.stages.classifier is None and OmegaConf.is_list(train_names):
        from torchrl_sketch.data.splits import PAPER_CATEGORIES

        trained = PAPER_CATEGORIES if spec == "paper" else list(spec) if OmegaConf.is_list(spec) else available
        missing = [name for name in train_names if name not in trained]
        if missing:
            errors.append(
                f"stages.classifier=null trains Theta on classifier.categories={spec!r}, which lacks the "
                f"data.train_categories {missing}: expected classifier.categories=all (or a list holding them), "
                "or stages.classifier=checkpoints/classifier_all.pt"
            )
    known = set(available)
    # Scoring named categories needs only those: `evaluate data.root=DIR eval.categories=[...]` may point
    # at a folder that holds nothing else. Training, or Table 3's default list, reads the data categories.
    scores_named = OmegaConf.is_list(OmegaConf.select(cfg, "eval.categories")) and OmegaConf.select(cfg, "pretrain") is None
    for key in CATEGORY_KEYS:
        if scores_named and key.startswith("data."):
            continue
        names = OmegaConf.select(cfg, key)
        if not OmegaConf.is_list(names):
            continue
        unknown = [name for name in names if name not in known]
        if unknown:
            errors.append(
                f"{key}: unknown categories {unknown}; the data root {root} has "
                f"{len(available)}: {', '.join(available)}"
            )
    return errors


def group_options(group: str) -> list[str]:
    """The options of a config group: the YAML files in ``conf/<group>/``."""
    return sorted(path.stem for path in (CONF_DIR / group).glob("*.yaml"))


def _is_device(value) -> bool:
    try:
        torch.device(str(value))
    except (RuntimeError, TypeError):
        return False
    return True


# ===================================================================== robot execution (execute)
# Schemas of conf/robot/*.yaml and conf/execute.yaml. The robot's own classes (Whiteboard, Gridmap,
# IKConfig, SimConfig) have no defaults either: torchrl_sketch.execute builds them from the
# validated node, so these YAML files are the only place their values live.
class Policy(str, Enum):
    """Where the robot's waypoints come from."""

    agent = "agent"    # the greedy trained agent redrawing the reference
    expert = "expert"  # the expert tracer's plan of the reference


class RenderMode(str, Enum):
    """Camera rendering: when a Vulkan device exists, always (fail without one), or never."""

    auto = "auto"
    on = "on"
    off = "off"


# "raise" is a Python keyword, hence the functional form; Hydra matches the member names.
OnUnreachable = Enum("OnUnreachable", {"raise": "raise", "warn": "warn"}, type=str)
OnUnreachable.__doc__ = "What IK does with a target it cannot reach: raise an error naming it, or warn."


class BoardOrientation(str, Enum):
    """How ``board=auto`` may place the whiteboard: upright facing the arm, or flat like a table."""

    vertical = "vertical"
    horizontal = "horizontal"


class BoardPlacement(str, Enum):
    """Where the board pose comes from: the arm's config (``board=arm``) or a search (``board=auto``)."""

    arm = "arm"
    auto = "auto"


@dataclass
class BoardSearchRegionSchema:
    min: list[float] = MISSING
    max: list[float] = MISSING


@dataclass
class ArmBoardSchema:
    centre: list[float] = MISSING
    normal: list[float] = MISSING
    up: list[float] = MISSING
    size: list[float] = MISSING
    thickness: float = MISSING
    search_regions: dict[str, BoardSearchRegionSchema] = MISSING  # by orientation: vertical, horizontal
    base_clearance: float = MISSING


@dataclass
class MarkerSchema:
    xyz: list[float] = MISSING
    rpy_deg: list[float] = MISSING
    length: float = MISSING
    back: float = MISSING
    radius: float = MISSING
    felt_length: float = MISSING
    mass: float = MISSING


@dataclass
class JointLimitsSchema:
    lower_deg: list[float] = MISSING
    upper_deg: list[float] = MISSING
    max_speed_deg_s: list[float] = MISSING
    max_acceleration_deg_s2: list[float] = MISSING


@dataclass
class CollisionSchema:
    fixed_links: list[str] = MISSING


@dataclass
class CameraViewSchema:
    name: str = MISSING
    eye: list[float] = MISSING
    target: list[float] = MISSING
    fov_deg: float = MISSING


@dataclass
class ArmConfig:
    name: str = MISSING
    description: str = MISSING
    urdf: str = MISSING
    base_link: str = MISSING
    flange_link: str = MISSING
    marker: MarkerSchema = MISSING
    joints: JointLimitsSchema = MISSING
    home_deg: list[float] = MISSING
    collision: CollisionSchema = MISSING
    floor_z: float = MISSING
    board: ArmBoardSchema = MISSING
    views: list[CameraViewSchema] = MISSING


@dataclass
class BoardSearchSchema:
    step: float = MISSING
    margin: float = MISSING
    tilt_margin_deg: float = MISSING
    restarts: int = MISSING
    iterations: int = MISSING


@dataclass
class BoardConfig:
    placement: BoardPlacement = MISSING
    centre: list[float] | None = MISSING
    normal: list[float] | None = MISSING
    up: list[float] | None = MISSING
    size: list[float] = MISSING
    thickness: float = MISSING
    search: BoardSearchSchema | None = MISSING


@dataclass
class GridmapConfig:
    cell_size: float = MISSING
    pen_lift: float = MISSING
    retreat: float = MISSING
    max_segment: float = MISSING


@dataclass
class IKSchema:
    max_tilt_deg: float = MISSING
    position_tolerance: float = MISSING
    tilt_tolerance_deg: float = MISSING
    iterations: int = MISSING
    sweeps: int = MISSING
    damping: float = MISSING
    max_step_rad: float = MISSING
    posture_gain: float = MISSING
    smoothing_iterations: int = MISSING
    tilt_weight: float = MISSING
    seed_restarts: int = MISSING
    seed: int = MISSING
    on_unreachable: OnUnreachable = MISSING


@dataclass
class TrajectorySchema:
    draw_speed: float = MISSING
    travel_speed: float = MISSING


@dataclass
class SimSchema:
    timestep: float = MISSING
    stiffness: float = MISSING
    damping: float = MISSING
    force_limit: float = MISSING
    settle_time: float = MISSING
    ink_threshold: float = MISSING
    image_size: int = MISSING
    render: RenderMode = MISSING
    camera_width: int = MISSING
    camera_height: int = MISSING
    camera_fps: float = MISSING
    ink_texture_size: int = MISSING


@dataclass
class BackendConfig:
    """What every ``conf/robot`` file has: the backend's name, which ``execute.run`` dispatches on."""

    name: str = MISSING


@dataclass
class RobotConfig(BackendConfig):
    simulate: bool = MISSING
    gridmap: GridmapConfig = MISSING
    ik: IKSchema = MISSING
    trajectory: TrajectorySchema = MISSING
    sim: SimSchema | None = MISSING  # null for robot=kinematic (no simulation)
    ink_threshold: float = MISSING
    image_size: int = MISSING


class PaperSize(str, Enum):
    """The plotter's paper: ISO A sizes, US letter, or ``plot.size_mm``."""

    a3 = "a3"
    a4 = "a4"
    a5 = "a5"
    letter = "letter"
    custom = "custom"


class Orientation(str, Enum):
    portrait = "portrait"    # the long side vertical
    landscape = "landscape"  # the long side horizontal


class HPGLDevice(str, Enum):
    """HP-GL dialect: ``generic`` (0.025 mm units, origin at the paper's bottom-left corner) or one of
    vpype's device profiles (their own units, origin and plot area)."""

    generic = "generic"
    hp7475a = "hp7475a"
    hp7440a = "hp7440a"
    hp7550 = "hp7550"
    dxy = "dxy"
    sketchmate = "sketchmate"
    artisan = "artisan"
    dmp_161 = "dmp_161"


@dataclass
class HPGLConfig:
    device: HPGLDevice = MISSING
    velocity_cm_s: int | None = MISSING


@dataclass
class GCodeConfig:
    start: list[str] = MISSING
    pen_up: list[str] = MISSING
    pen_down: list[str] = MISSING
    end: list[str] = MISSING
    draw_feed_mm_min: float = MISSING
    travel_feed_mm_min: float = MISSING
    vertical_flip: bool = MISSING


@dataclass
class PlotConfig:
    paper: PaperSize = MISSING
    orientation: Orientation = MISSING
    size_mm: list[float] | None = MISSING
    margin_mm: float = MISSING
    linesort: bool = MISSING
    pen_width_mm: float = MISSING
    hpgl: HPGLConfig = MISSING
    gcode: GCodeConfig = MISSING


@dataclass
class PlotterConfig(BackendConfig):
    """``robot=plotter``: the strokes as files for a pen plotter, no arm."""

    plot: PlotConfig = MISSING


@dataclass
class SketchConfig:
    category: str = MISSING
    index: int = MISSING
    file: str | None = MISSING


@dataclass
class ExecuteRoot(RunConfig):
    data: DataConfig = MISSING
    expert: ExpertConfig = MISSING
    robot: BackendConfig = MISSING  # RobotConfig (an arm) or PlotterConfig (a pen plotter)
    arm: ArmConfig = MISSING
    board: BoardConfig = MISSING
    sketch: SketchConfig = MISSING
    policy: Policy = MISSING
    checkpoint: str | None = MISSING
    lookahead_candidates: int = MISSING
    lookahead_moves: int | None = MISSING
    max_moves: int = MISSING
    waypoints: str | None = MISSING


ConfigStore.instance().store(group="robot", name="schema", node=RobotConfig)
ConfigStore.instance().store(group="robot", name="plotter_schema", node=PlotterConfig)
ConfigStore.instance().store(group="arm", name="schema", node=ArmConfig)
ConfigStore.instance().store(group="board", name="schema", node=BoardConfig)
ConfigStore.instance().store(name="execute_schema", node=ExecuteRoot)

ROBOT_POSITIVE = (
    "max_moves", "lookahead_candidates", "lookahead_moves", "board.thickness", "robot.gridmap.cell_size", "robot.gridmap.pen_lift", "robot.gridmap.max_segment",
    "robot.ik.max_tilt_deg", "robot.ik.position_tolerance", "robot.ik.iterations",
    "robot.ik.damping", "robot.ik.max_step_rad", "robot.ik.tilt_weight", "robot.ik.seed_restarts",
    "robot.ink_threshold", "robot.image_size", "robot.sim.timestep", "robot.sim.stiffness", "robot.sim.force_limit",
    "robot.trajectory.draw_speed", "robot.trajectory.travel_speed", "robot.sim.ink_threshold",
    "robot.sim.image_size", "robot.sim.camera_width", "robot.sim.camera_height", "robot.sim.camera_fps",
    "robot.sim.ink_texture_size", "arm.marker.length", "arm.marker.radius", "arm.marker.mass", "arm.board.thickness",
    "board.search.step", "board.search.restarts", "board.search.iterations",
)
ROBOT_NON_NEGATIVE = (
    "sketch.index", "robot.gridmap.retreat", "robot.ik.tilt_tolerance_deg", "robot.ik.sweeps", "robot.ik.posture_gain",
    "robot.ik.smoothing_iterations", "robot.sim.damping", "robot.sim.settle_time", "arm.marker.back",
    "arm.marker.felt_length", "arm.board.base_clearance", "board.search.margin", "board.search.tilt_margin_deg",
)


def _vector(length: int, nonzero: bool = False, positive: bool = False):
    def ok(value) -> bool:
        if not OmegaConf.is_list(value) and not isinstance(value, (list, tuple)) or len(value) != length:
            return False
        if positive and not all(v > 0 for v in value):
            return False
        return not nonzero or any(abs(v) > 1e-9 for v in value)

    return ok


def _board_pose_errors(cfg: DictConfig, prefix: str) -> list[str]:
    """``<prefix>.centre/normal/up/size``: shapes, and canvas up not along the normal."""
    errors: list[str] = []
    _check(errors, cfg, f"{prefix}.centre", _vector(3), "3 numbers (x, y, z) in metres")
    _check(errors, cfg, f"{prefix}.normal", _vector(3, nonzero=True), "a non-zero 3-vector")
    _check(errors, cfg, f"{prefix}.up", _vector(3, nonzero=True), "a non-zero 3-vector")
    _check(errors, cfg, f"{prefix}.size", _vector(2, positive=True), "2 numbers (width, height) > 0 in metres")
    normal, up = OmegaConf.select(cfg, f"{prefix}.normal"), OmegaConf.select(cfg, f"{prefix}.up")
    if normal is not None and up is not None and _vector(3, nonzero=True)(normal) and _vector(3, nonzero=True)(up):
        import numpy as np

        n, u = np.asarray(list(normal), float), np.asarray(list(up), float)
        if np.linalg.norm(np.cross(n, u)) < 1e-6 * np.linalg.norm(n) * np.linalg.norm(u):
            errors.append(f"{prefix}.up={list(up)} is parallel to {prefix}.normal={list(normal)}: "
                          "expected a direction in the board's plane (canvas up)")
    return errors


def robot_errors(cfg: DictConfig) -> list[str]:
    """Range checks of the robot, arm and board groups and the execute entry point (see :func:`validate`)."""
    errors: list[str] = []
    for key in ROBOT_POSITIVE:
        _check(errors, cfg, key, _positive, "a number > 0")
    for key in ROBOT_NON_NEGATIVE:
        _check(errors, cfg, key, _non_negative, "a number >= 0")
    errors += _board_pose_errors(cfg, "arm.board")
    errors += _board_pose_errors(cfg, "board")
    pose = [OmegaConf.select(cfg, f"board.{key}") for key in ("centre", "normal", "up")]
    if OmegaConf.select(cfg, "board") is not None and any(v is None for v in pose) and not all(v is None for v in pose):
        errors.append("board.centre, board.normal and board.up: expected all three (an explicit pose) or none "
                      "(board=auto searches for one)")
    if OmegaConf.select(cfg, "board") is not None and all(v is None for v in pose) and OmegaConf.select(cfg, "board.search") is None:
        errors.append("board: no pose (centre/normal/up are null) and no search settings: use board=arm or board=auto")
    max_tilt = OmegaConf.select(cfg, "robot.ik.max_tilt_deg")
    if max_tilt is not None and max_tilt >= 90:
        errors.append(f"robot.ik.max_tilt_deg={max_tilt}: expected less than 90 degrees off the board normal")
    for index, view in enumerate(OmegaConf.select(cfg, "arm.views") or []):
        where = f"arm.views[{index}]"
        for key, check, expected in (("eye", _vector(3), "3 numbers"), ("target", _vector(3), "3 numbers")):
            if not check(view[key]):
                errors.append(f"{where}.{key}={view[key]!r}: expected {expected} (board frame: right, down, out of the face; metres)")
        if not 0 < view.fov_deg < 180:
            errors.append(f"{where}.fov_deg={view.fov_deg}: expected a vertical field of view in (0, 180) degrees")
    if OmegaConf.select(cfg, "arm") is not None:
        errors += arm_errors(cfg.arm)
    return errors


def arm_errors(arm: DictConfig) -> list[str]:
    """An arm config against its URDF: links that exist, one limit per joint between base and flange, sane limits."""
    import math
    import xml.etree.ElementTree as ET

    where = f"arm={arm.name}"
    urdf = Path(arm.urdf) if Path(arm.urdf).is_absolute() else CONF_DIR.parent / arm.urdf
    if not urdf.is_file():
        return [f"{where}: arm.urdf={arm.urdf!r}: no such file (relative paths are relative to the repository root)"]
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as error:
        return [f"{where}: arm.urdf={arm.urdf!r} is not valid XML ({error})"]
    links = {link.get("name") for link in root.iter("link")}
    errors = [f"{where}: arm.{key}={arm_value!r} is not a link of {arm.urdf} (links: {', '.join(sorted(links))})"
              for key, arm_value in (("base_link", arm.base_link), ("flange_link", arm.flange_link))
              if arm_value not in links]
    errors += [f"{where}: arm.collision.fixed_links: {name!r} is not a link of {arm.urdf}"
               for name in arm.collision.fixed_links if name not in links]
    if errors:
        return errors
    parent_joint = {joint.find("child").get("link"): joint for joint in root.iter("joint")}
    chain, link = [], arm.flange_link
    while link != arm.base_link:
        if link not in parent_joint:
            return [f"{where}: arm.flange_link={arm.flange_link!r} is not below arm.base_link={arm.base_link!r} in {arm.urdf}"]
        joint = parent_joint[link]
        if joint.get("type") in ("revolute", "continuous", "prismatic"):
            chain.append(joint)
        link = joint.find("parent").get("link")
    chain.reverse()
    names = [joint.get("name") for joint in chain]
    joints = arm.joints
    for key in ("lower_deg", "upper_deg", "max_speed_deg_s", "max_acceleration_deg_s2"):
        if len(joints[key]) != len(chain):
            errors.append(f"{where}: arm.joints.{key} has {len(joints[key])} values, expected one per joint "
                          f"of the chain {arm.base_link} -> {arm.flange_link}: {len(chain)} ({', '.join(names)})")
    if len(arm.home_deg) != len(chain):
        errors.append(f"{where}: arm.home_deg has {len(arm.home_deg)} values, expected {len(chain)} ({', '.join(names)})")
    if errors:
        return errors
    for k, joint in enumerate(chain):
        low, high = joints.lower_deg[k], joints.upper_deg[k]
        limit = joint.find("limit")
        if low >= high:
            errors.append(f"{where}: joint {names[k]}: arm.joints.lower_deg[{k}]={low} >= upper_deg[{k}]={high}")
        if limit is not None and joint.get("type") != "continuous":
            urdf_low, urdf_high = math.degrees(float(limit.get("lower", 0))), math.degrees(float(limit.get("upper", 0)))
            if low < urdf_low - 1e-3 or high > urdf_high + 1e-3:
                errors.append(f"{where}: joint {names[k]}: limits [{low}, {high}] deg exceed the URDF's "
                              f"[{urdf_low:.3f}, {urdf_high:.3f}] deg")
        if not low <= arm.home_deg[k] <= high:
            errors.append(f"{where}: arm.home_deg[{k}]={arm.home_deg[k]} is outside joint {names[k]}'s limits [{low}, {high}] deg")
        for key in ("max_speed_deg_s", "max_acceleration_deg_s2"):
            if joints[key][k] <= 0:
                errors.append(f"{where}: arm.joints.{key}[{k}]={joints[key][k]}: expected a number > 0")
    regions = arm.board.search_regions
    orientations = [orientation.value for orientation in BoardOrientation]
    if not regions:
        errors.append(f"{where}: arm.board.search_regions is empty: expected a region for {' and/or '.join(orientations)}")
    for orientation, region in regions.items():
        key = f"arm.board.search_regions.{orientation}"
        if orientation not in orientations:
            errors.append(f"{where}: {key}: expected the orientations {', '.join(orientations)}")
        if not (_vector(3)(region.min) and _vector(3)(region.max)) or any(a > b for a, b in zip(region.min, region.max)):
            errors.append(f"{where}: {key} min={list(region.min)} max={list(region.max)}: expected two 3-vectors "
                          "with min <= max (the box where board=auto may put the board centre)")
    return errors


PLOT_POSITIVE = ("robot.plot.pen_width_mm", "robot.plot.hpgl.velocity_cm_s", "robot.plot.gcode.draw_feed_mm_min",
                 "robot.plot.gcode.travel_feed_mm_min")


def plot_errors(cfg: DictConfig) -> list[str]:
    """Checks of ``robot=plotter``: positive speeds, a paper with room inside the margin, a device that takes it."""
    plot = OmegaConf.select(cfg, "robot.plot")
    if plot is None:
        return []
    errors: list[str] = []
    for key in PLOT_POSITIVE:
        _check(errors, cfg, key, _positive, "a number > 0")
    _check(errors, cfg, "robot.plot.margin_mm", _non_negative, "a number >= 0")
    paper, size = plot.paper.value, plot.size_mm
    if paper == "custom" and not _vector(2, positive=True)(size):
        errors.append(f"robot.plot.size_mm={size!r}: robot.plot.paper=custom expects [width, height] in mm, both > 0")
    elif paper != "custom" and size is not None:
        errors.append(f"robot.plot.size_mm={list(size)!r} with robot.plot.paper={paper}: "
                      "expected size_mm=null, or paper=custom to use it")
    elif 2 * plot.margin_mm >= min(paper_size_mm(plot)):
        errors.append(f"robot.plot.margin_mm={plot.margin_mm}: leaves no room on {paper} paper "
                      f"({' x '.join(f'{side:g}' for side in paper_size_mm(plot))} mm); expected less than half its short side")
    device = plot.hpgl.device.value
    if device != "generic" and not errors:
        from vpype import config_manager

        papers = config_manager.get_plotter_config(device).paper_configs
        if not any(paper in (known.name, *known.aka_names) for known in papers):
            listed = ", ".join(known.name for known in papers)
            errors.append(f"robot.plot.hpgl.device={device} has no {paper} paper (its papers: {listed}); "
                          "expected one of them, or robot.plot.hpgl.device=generic")
    return errors


def paper_size_mm(plot: DictConfig) -> tuple[float, float]:
    """(width, height) of ``robot.plot``'s paper in millimetres, turned to its ``orientation``."""
    if plot.paper.value == "custom":
        short, long = sorted(float(side) for side in plot.size_mm)
    else:
        from vpype import PAGE_SIZES, convert_length

        short, long = sorted(side / convert_length("mm") for side in PAGE_SIZES[plot.paper.value])
    return (short, long) if plot.orientation.value == "portrait" else (long, short)
