"""The evaluation run behind Table 3 and Fig. 5: test sketches -> greedy episodes -> files.

Sketches: the first ``eval.per_category`` drawings of each category's *test* split (the key_id
hash split of :func:`torchrl_sketch.data.split_drawings`), for the 8 training categories and, for
consistency, for categories the agent never saw as well. Three policies redraw them in the
Double-DQN episode (``dqn.pixel_strokes`` steps rewarded by pixel similarity, up to
``dqn.total_strokes`` rewarded by ``Theta``), each in one batched environment holding every
sketch: the agent (argmax Q), the same network before Double-DQN (the pre-training checkpoint)
and the closed-loop expert that redraws the reference's own strokes (the budget's ceiling). With
``eval.lookahead_candidates`` K > 1 the agent and the network before it both plan: each move (or
each of the first ``eval.lookahead_moves``) the best of their top K by rollouts to the episode's end
(:func:`torchrl_sketch.training.lookahead.lookahead_policy`).

Categories the classifier was not trained on have no ``Theta``: their classifier-phase rewards
are NaN, so ``reward`` and ``theta_reward`` are NaN there while ``pixel_reward`` is still reported.

Outputs in ``out_dir``: ``table3.csv`` / ``table3.md`` (:mod:`torchrl_sketch.evaluation.table3`),
``sketches.csv`` (one row per sketch), ``metrics.json`` (means), ``waypoints/<category>_<i>.json``
(the agent's pen plan, the robot's input), ``figures/<category>_<i>.png`` and ``overview.png``
(Fig. 5). ``<category>`` has spaces replaced by underscores; ``i`` counts a category's sketches.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig

from torchrl_sketch.data import (
    Drawing,
    available_categories,
    build_references,
    category_stats,
    first_test_drawings,
    load_category,
    sketch_stats,
)
from torchrl_sketch.envs import Episodes, run_episodes
from torchrl_sketch.evaluation import figures, table3
from torchrl_sketch.models import load_agent
from torchrl_sketch.models.classifier import ClassifierReward, load_classifier
from torchrl_sketch.models.qnet import avoids_revisits
from torchrl_sketch.runs import load_checkpoint, repo_path, write_json_atomic
from torchrl_sketch.training.common import make_expert
from torchrl_sketch.training.expert import expert_policy
from torchrl_sketch.training.lookahead import lookahead_policy, planned_moves


class KnownCategoryTheta:
    """``Theta`` for an evaluation list that may hold categories the classifier does not know.

    Known categories get the classifier's probability (:class:`ClassifierReward`); the others NaN,
    so their classification reward is reported as undefined rather than guessed.
    """

    def __init__(self, classifier: Path | None, categories: Sequence[str], device: torch.device) -> None:
        self.reward: ClassifierReward | None = None
        known: list[str] = []
        if classifier is not None:
            model, checkpoint = load_classifier(classifier, map_location=device)
            known = [name for name in categories if name in checkpoint["categories"]]
            if known:
                self.reward = ClassifierReward(model, checkpoint["categories"], env_categories=known)
        self.known = known
        self.local_index = torch.tensor([known.index(name) if name in known else -1 for name in categories],
                                        dtype=torch.int64, device=device)

    def __call__(self, canvas_packed: torch.Tensor, category: torch.Tensor) -> torch.Tensor:
        local = self.local_index.to(category.device)[category]
        theta = torch.full(category.shape, math.nan, dtype=torch.float32, device=canvas_packed.device)
        known = local >= 0
        if self.reward is not None and bool(known.any()):
            theta[known] = self.reward(canvas_packed[known], local[known])
        return theta


def evaluated_categories(cfg: DictConfig) -> list[str]:
    """``eval.categories``: null for the paper's 13 (train, then test categories), ``all`` for every
    category file under ``data.root``, or the listed names."""
    if cfg.eval.categories is None:
        return [*cfg.data.train_categories, *cfg.data.test_categories]
    if cfg.eval.categories == "all":
        return available_categories(cfg.data.root)
    return list(cfg.eval.categories)


def evaluation_sketches(cfg: DictConfig, categories: Sequence[str]) -> tuple[list[Drawing], dict[str, dict]]:
    """The evaluated drawings (category by category) and each category's whole-file figures."""
    repeated = sorted({name for name in categories if list(categories).count(name) > 1})
    if repeated:
        raise ValueError(f"eval.categories lists {repeated} more than once")
    drawings = first_test_drawings(cfg.data.root, categories, int(cfg.eval.per_category), cfg.data.test_fraction,
                             cfg.data.limit_per_category)
    category_figures = {category: category_stats(load_category(cfg.data.root, category, limit=cfg.data.limit_per_category))
                        for category in categories}
    return drawings, category_figures


def evaluate_agent(
    cfg: DictConfig,
    checkpoint: Path,
    out_dir: Path,
    classifier: Path | None = None,
    pretrained: Path | None = None,
) -> dict:
    """Evaluate the agent of ``checkpoint``, write Table 3 and Fig. 5 into ``out_dir``, return the means.

    ``classifier`` provides ``Theta`` (``None``: the classifier-phase reward is NaN); ``pretrained``
    is the agent before Double-DQN, acting with the agent's revisit mask (``None``: its column is NaN). Reads ``cfg.data``, ``cfg.env``,
    ``cfg.dqn.pixel_strokes`` / ``total_strokes``, ``cfg.eval``, ``cfg.device`` and ``cfg.seed``.
    """
    out_dir = Path(out_dir)
    trained = load_checkpoint(checkpoint, "cpu")
    check_test_split(cfg, trained.get("config"), checkpoint)
    out_dir.mkdir(parents=True, exist_ok=True)
    device = torch.device(cfg.device)
    categories = evaluated_categories(cfg)
    drawings, category_figures = evaluation_sketches(cfg, categories)
    canvas_size, margin = int(cfg.data.canvas_size), int(cfg.data.margin)
    references = build_references(drawings, categories, canvas_size, margin).to(device)
    theta = KnownCategoryTheta(classifier, categories, device)
    env = instantiate(cfg.env, references=references, theta=theta, batch_size=len(drawings), device=device)

    candidates, moves = int(cfg.eval.lookahead_candidates), cfg.eval.lookahead_moves
    agent_actor = load_agent(checkpoint, device)
    agent = run_episodes(env, lookahead_policy(agent_actor, env, candidates, moves))
    expert = run_episodes(env, expert_policy(make_expert(cfg, references, drawings)))
    # The network before Double-DQN, acting as the agent acts (revisit mask, lookahead).
    before = (run_episodes(env, lookahead_policy(load_agent(pretrained, device, avoid_revisits=avoids_revisits(agent_actor)),
                                                 env, candidates, moves))
              if pretrained is not None else None)

    sketches = _sketch_records(drawings, agent, expert, before)
    trained_on = trained.get("categories") or list(cfg.data.train_categories)
    rows = table3.category_rows(sketches, categories, trained_on, category_figures)
    which_moves = "each move" if moves is None else f"each of the first {moves} moves"
    planning = f", {which_moves} the best of {candidates} by rollouts" if candidates > 1 else ""
    title = f"Table 3: {Path(checkpoint).name}{planning}, {len(drawings)} test sketches"
    table3.write_csv(out_dir / "table3.csv", rows, table3.COLUMNS)
    table3.write_markdown(out_dir / "table3.md", rows, title)
    table3.write_csv(out_dir / "sketches.csv", sketches, ["category", "index", "key_id", *table3.MEASURED_COLUMNS])
    _write_waypoints(out_dir / "waypoints", sketches, agent, canvas_size)
    _write_figures(out_dir, sketches, agent, categories, bool(cfg.eval.figures))

    by_name = {row["category"]: _json_row(row) for row in rows}
    metrics = {
        "checkpoint": str(checkpoint),
        "pretrained": None if pretrained is None else str(pretrained),
        "classifier": None if classifier is None else str(classifier),
        "classifier_categories": theta.known,
        "lookahead_candidates": candidates,
        "lookahead_moves": planned_moves(candidates, moves),
        "sketches": len(drawings),
        "all_sketches": {column: _sketch_mean(sketches, column) for column in table3.MEASURED_COLUMNS},
        "train_mean": by_name.get(table3.MEAN_ROWS["train"]),
        "test_mean": by_name.get(table3.MEAN_ROWS["test"]),
        "categories": {category: by_name[category] for category in categories},
    }
    metrics = _json_safe(metrics)
    write_json_atomic(out_dir / "metrics.json", metrics)
    print((out_dir / "table3.md").read_text())
    return metrics


def check_test_split(cfg: DictConfig, trained_config: dict | None, checkpoint: Path) -> None:
    """Refuse a ``data.test_fraction`` other than the one the agent was trained with.

    A larger one would move drawings the agent trained on into the test set; a smaller one would
    report on fewer sketches than the run held out, under the same name.
    """
    trained = ((trained_config or {}).get("data") or {}).get("test_fraction")
    if trained is not None and float(trained) != float(cfg.data.test_fraction):
        raise ValueError(
            f"data.test_fraction={cfg.data.test_fraction} differs from the {trained} that {checkpoint} was trained "
            f"with: its test split would no longer be the sketches held out from training; pass "
            f"data.test_fraction={trained}"
        )


def pretraining_history(checkpoint: Path) -> list[dict]:
    """The evaluations of a pre-trained network and of every run it was fine-tuned from, in order.

    A run started from ``pretrain.init`` (a DAgger refinement, say) keeps only its own evaluations;
    this follows the ``init`` chain back while those checkpoints exist and are pre-training checkpoints
    (a Double-DQN agent as ``init`` ends it: its evaluations count strokes, not epochs) and counts epochs
    from the first run's start. Each row gains ``"run"``: 0 for the first run, 1 for the next, ...
    """
    chain, seen, path = [], set(), Path(checkpoint)
    while path.resolve() not in seen:  # a run fine-tuned in place names its own checkpoint as init
        seen.add(path.resolve())
        payload = load_checkpoint(path, "cpu")
        if chain and "epoch" not in payload:
            break
        chain.append(payload)
        init = ((chain[-1].get("config") or {}).get("pretrain") or {}).get("init")
        if init is None or not repo_path(init).is_file():
            break
        path = repo_path(init)
    rows, offset = [], 0
    for run, payload in enumerate(reversed(chain)):
        rows += [{**row, "epoch": offset + row["epoch"], "run": run} for row in payload.get("history", [])]
        offset += int(payload.get("epoch", 0))
    return rows


def write_learning_curve(path: Path, pretrained: Path | None, agent: Path | None) -> Path:
    """``learning_curve.png`` from the evaluation histories the training checkpoints keep."""
    pretraining = [] if pretrained is None else pretraining_history(pretrained)
    double_dqn = [] if agent is None else list(load_checkpoint(agent, "cpu").get("history", []))
    return figures.learning_curve_figure(Path(path), pretraining, double_dqn)


def _sketch_records(
    drawings: Sequence[Drawing], agent: Episodes, expert: Episodes, before: Episodes | None
) -> list[dict]:
    """One record per sketch: identity, the three policies' results and the sketch's figures."""
    per_category: dict[str, int] = {}
    nan = torch.full((len(drawings),), math.nan)
    columns = {
        "similarity": agent.similarity,
        "mse_similarity": agent.mse_similarity,
        "blank_mse_similarity": agent.blank_mse_similarity,
        "reward": agent.total_reward,
        "pen_up_loop": agent.pen_up_loop.float(),
        "unfinished": agent.unfinished.float(),
        "moves_to_completion": agent.moves_to_completion.float(),
        "pixel_reward": agent.pixel_reward,
        "theta_reward": agent.theta_reward,
        "expert_similarity": expert.similarity,
        "expert_reward": expert.total_reward,
        "pretrained_similarity": nan if before is None else before.similarity,
        "pretrained_reward": nan if before is None else before.total_reward,
    }
    records = []
    for row, drawing in enumerate(drawings):
        index = per_category.get(drawing.category, 0)
        per_category[drawing.category] = index + 1
        record = {"category": drawing.category, "index": index, "key_id": drawing.key_id, "row": row}
        record.update({name: float(values[row]) for name, values in columns.items()})
        record.update(sketch_stats(drawing))
        records.append(record)
    return records


def file_stem(category: str, index: int) -> str:
    """``<category>_<index>`` with spaces replaced, the name of a sketch's waypoint and figure files."""
    return f"{category.replace(' ', '_')}_{index}"


def _write_waypoints(folder: Path, sketches: Sequence[dict], agent: Episodes, canvas_size: int) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for sketch in sketches:
        write_json_atomic(folder / f"{file_stem(sketch['category'], sketch['index'])}.json", {
            "canvas_size": canvas_size,
            "category": sketch["category"],
            "key_id": sketch["key_id"],
            "waypoints": agent.waypoints[sketch["row"]].tolist(),
        })


def _write_figures(
    out_dir: Path, sketches: Sequence[dict], agent: Episodes, categories: Sequence[str], per_sketch: bool
) -> None:
    """Fig. 5 per sketch (when ``per_sketch``) and the overview: the first sketch of each category."""
    folder = out_dir / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    panels = {}
    for sketch in sketches:
        row = sketch["row"]
        reference, final, waypoints = (agent.reference[row].numpy(), agent.canvas[row].numpy(),
                                       agent.waypoints[row].numpy())
        if per_sketch:
            title = f"{sketch['category']} {sketch['key_id']}: similarity {100 * sketch['similarity']:.1f}%"
            figures.sketch_figure(folder / f"{file_stem(sketch['category'], sketch['index'])}.png",
                                  reference, final, waypoints, title)
        panels.setdefault(sketch["category"], (sketch["category"], reference, final, waypoints))
    figures.overview_figure(out_dir / "overview.png", [panels[category] for category in categories])


def _sketch_mean(sketches: Sequence[dict], column: str) -> float:
    """Mean over all sketches (NaN skipped), in % for similarities, as in the table."""
    values = np.array([float(sketch[column]) for sketch in sketches])
    finite = values[np.isfinite(values)]
    scale = 100.0 if column in table3.PERCENT_COLUMNS else 1.0
    return scale * float(finite.mean()) if len(finite) else math.nan


def _json_row(row: dict) -> dict:
    return {key: value for key, value in row.items() if key != "category"}


def _json_safe(value):
    """NaN becomes ``null``, so ``metrics.json`` is strict JSON."""
    if isinstance(value, dict):
        return {key: _json_safe(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_json_safe(item) for item in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
