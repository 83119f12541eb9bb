"""The layer probe: each layer group's change alone, on the validation sketches the run evaluated."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf

from torchrl_sketch.evaluation.layer_changes import LAYER_GROUPS, main, random_change
from torchrl_sketch.models.qnet import QNetwork, load_agent, make_qvalue_actor
from torchrl_sketch.precision import use_bf16
from torchrl_sketch.runs import REPO_ROOT, load_checkpoint, save_checkpoint
from torchrl_sketch.training.common import evaluation_references, greedy_similarity

AGENT, START = REPO_ROOT / "checkpoints" / "agent_dqn.pt", REPO_ROOT / "checkpoints" / "pretrained_qnet.pt"


def rows_by_group(*argv) -> dict[str, dict]:
    return {row["layers"]: row for row in main([*map(str, argv), "--per-category", "1"])}


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_a_calibrated_head_alone_changes_no_ranking():
    """The shipped agent is its start with the Q-head calibrated (a shift every Q-value of a state shares):
    no group's change counts, and every row draws as the start does."""
    rows = rows_by_group(AGENT, START)
    assert list(rows) == ["none (the start)", *LAYER_GROUPS, "all (the agent)"]
    assert all(row["relative_change"] < 1e-4 for row in rows.values())  # float32 rounding of the shift
    assert len({(row["similarity"], row["unfinished"]) for row in rows.values()}) == 1


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_a_change_in_one_group_shows_in_that_row_and_the_agents_alone(tmp_path):
    checkpoint = load_checkpoint(AGENT)
    generator = torch.Generator().manual_seed(0)
    for key, value in checkpoint["actor"].items():
        if "local_network." in key:
            value.add_(0.5 * value.std() * torch.randn(value.shape, generator=generator))
    changed = tmp_path / "changed.pt"
    save_checkpoint(changed, checkpoint)
    rows = rows_by_group(changed, START)

    cfg = OmegaConf.create(checkpoint["config"])
    references = evaluation_references(cfg, 1)
    drawn = greedy_similarity(cfg, load_agent(changed, bf16=use_bf16(cfg)), references, int(cfg.dqn.total_strokes))
    assert rows["all (the agent)"]["similarity"] == pytest.approx(drawn["eval/similarity"])
    assert rows["local convolution"]["similarity"] == rows["all (the agent)"]["similarity"]
    assert rows["local convolution"]["relative_change"] > 0.1
    others = [group for group in LAYER_GROUPS if group != "local convolution"]
    assert all(rows[group]["relative_change"] < 1e-4 for group in others)
    assert all(rows[group]["similarity"] == rows["none (the start)"]["similarity"] for group in others)
    assert rows["none (the start)"]["similarity"] != rows["all (the agent)"]["similarity"], "the change draws otherwise"


def test_networks_of_different_shapes_are_refused(tmp_path):
    checkpoint = load_checkpoint(AGENT)
    checkpoint["network"] = {**checkpoint["network"], "hidden_size": 256}
    checkpoint["actor"] = make_qvalue_actor(QNetwork(**checkpoint["network"]), avoid_revisits=True).state_dict()
    other = tmp_path / "other.pt"
    save_checkpoint(other, checkpoint)
    with pytest.raises(ValueError, match="different networks"):
        main([str(other), str(START), "--per-category", "1"])


def test_a_random_change_is_as_large_as_the_agents_in_every_parameter_and_no_shift_of_the_head():
    generator = torch.Generator().manual_seed(0)
    local, head = "module.0.module.qnet.local_network.0.weight", "module.0.module.qnet.output_network.2.weight"
    start = {local: torch.randn(8, 3, generator=generator), head: torch.randn(6, 4, generator=generator)}
    agent = {local: start[local] + 0.1 * torch.randn(8, 3, generator=generator),
             head: start[head] + torch.randn(1, 4, generator=generator)}  # the same shift for every action
    changed = random_change(start, agent, torch.Generator().manual_seed(1))
    assert (changed[local] - start[local]).norm() == pytest.approx(float((agent[local] - start[local]).norm()))
    assert not torch.allclose(changed[local], agent[local])
    assert torch.allclose(changed[head], start[head], atol=1e-6), "a shared shift re-ranks nothing, so none is drawn"
