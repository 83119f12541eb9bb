"""Configs are checked when they are composed: a bad value names its key and what is allowed."""

from __future__ import annotations

import subprocess
import sys

import pytest
from hydra.errors import ConfigCompositionException

from torchrl_sketch.config import ConfigError, compose_config
from torchrl_sketch.runs import REPO_ROOT

ENTRY_POINTS = ("train", "pretrain", "train_classifier", "evaluate")


@pytest.mark.parametrize("name", ENTRY_POINTS)
def test_every_entry_point_config_composes_and_validates(name):
    compose_config(name)


def _cause(error: BaseException) -> str:
    return str(error.__cause__ or error)


def test_unknown_choice_names_the_allowed_values():
    with pytest.raises(ConfigCompositionException) as error:
        compose_config("train", ["pretrain.source=foo"])
    assert "pretrain.source" in _cause(error.value)
    assert "random_strokes, expert, dagger" in _cause(error.value)


def test_wrong_type_and_unknown_key_fail_at_composition():
    with pytest.raises(ConfigCompositionException) as error:
        compose_config("train", ["data.train_size=abc"])
    assert "data.train_size" in _cause(error.value) and "abc" in _cause(error.value)
    with pytest.raises(ConfigCompositionException, match="dqn.gama"):
        compose_config("train", ["dqn.gama=0.5"])


def test_out_of_range_values_are_all_listed():
    with pytest.raises(ConfigError) as error:
        compose_config("train", ["env.total_strokes=-5", "dqn.epsilon=1.5", "device=gpu", "eval.lookahead_candidates=0",
                                "eval.lookahead_moves=0"])
    message = str(error.value)
    assert "eval.lookahead_candidates=0: expected a number > 0" in message
    assert "eval.lookahead_moves=0: expected a number > 0" in message
    assert "env.total_strokes=-5: expected a number > 0" in message
    assert "dqn.epsilon=1.5: expected a number in [0, 1]" in message
    assert "device='gpu'" in message


def test_dagger_refinements_need_a_dagger_network():
    with pytest.raises(ConfigError, match=r"pretrain.dagger.refine.runs=2 refines a DAgger network, but pretrain.source=random_strokes"):
        compose_config("train", ["pretrain.dagger.refine.runs=2"])
    compose_config("train", ["pretrain.dagger.refine.runs=2", "pretrain.source=dagger"])


def test_demonstrations_and_self_imitation_leave_room_for_fresh_transitions():
    with pytest.raises(ConfigError, match=r"dqn.demonstrations.share=0.5 \+ dqn.self_imitation.share=0.5 >= 1"):
        compose_config("train", ["dqn.demonstrations.share=0.5", "dqn.self_imitation.share=0.5"])
    compose_config("train", ["dqn.demonstrations.share=0.5", "dqn.self_imitation.share=0.25"])


def test_demonstration_files_must_exist(tmp_path):
    missing = tmp_path / "demonstrations.pt"
    with pytest.raises(ConfigError, match=rf"dqn.demonstrations.files\[0\]='{missing}': no such file"):
        compose_config("train", [f"dqn.demonstrations.files=[{missing}]"])


def test_a_return_gain_threshold_needs_the_lookahead():
    with pytest.raises(ConfigError, match=r"min_return_gain=1.0 with dqn.demonstrations.source=expert: .* expected source=lookahead"):
        compose_config("train", ["dqn.demonstrations.min_return_gain=1.0"])
    with pytest.raises(ConfigError, match=r"dqn.demonstrations.min_return_gain=-0.5: expected a return gain >= 0"):
        compose_config("train", ["dqn.demonstrations.source=lookahead", "dqn.demonstrations.min_return_gain=-0.5"])
    compose_config("train", ["dqn.demonstrations.source=lookahead", "dqn.demonstrations.min_return_gain=1.0"])


def test_munchausen_needs_one_step_transitions_and_a_lower_clip():
    with pytest.raises(ConfigError, match=r"dqn.munchausen.alpha=0.9 with dqn.n_steps=3: .* expected dqn.n_steps=1"):
        compose_config("train", ["dqn.munchausen.alpha=0.9", "dqn.n_steps=3"])
    with pytest.raises(ConfigError, match=r"dqn.munchausen.clip=0.5: .* expected a number <= 0"):
        compose_config("train", ["dqn.munchausen.alpha=0.9", "dqn.munchausen.clip=0.5"])
    with pytest.raises(ConfigError, match=r"dqn.munchausen.tau=0.0: expected a number > 0"):
        compose_config("train", ["dqn.munchausen.tau=0"])
    compose_config("train", ["dqn.munchausen.alpha=0.9", "dqn.n_steps=1"])
    compose_config("train", ["dqn.n_steps=3"])  # alpha 0: off, any n


def test_the_guide_leaves_the_agent_some_moves_of_every_episode():
    with pytest.raises(ConfigError, match=r"dqn.guide.horizon=150: .* expected a horizon below 150"):
        compose_config("train", ["dqn.guide.horizon=150"])
    with pytest.raises(ConfigError, match=r"dqn.guide with collector.num_workers=2: .* expected collector.num_workers=0"):
        compose_config("train", ["dqn.guide.horizon_end=10", "collector.num_workers=2"])
    compose_config("train", ["dqn.guide.horizon=149"])


def test_the_command_line_fails_before_loading_any_data(tmp_path):
    """A bad override stops the real entry point at once, even with no data root at all."""
    result = subprocess.run(
        [sys.executable, "-m", "torchrl_sketch.train", "env.total_strokes=-5", f"data.root={tmp_path / 'absent'}",
         f"hydra.run.dir={tmp_path / 'run'}"],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=120, check=False,
    )
    assert result.returncode != 0
    assert "env.total_strokes=-5: expected a number > 0" in result.stderr
    assert "data root" not in result.stderr


def test_restarts_need_the_loops_own_env_and_episodes_that_may_start_anywhere():
    with pytest.raises(ConfigError, match=r"dqn.restart.share=0.5 with collector.num_workers=2: .* expected collector.num_workers=0"):
        compose_config("train", ["dqn.restart.share=0.5", "collector.num_workers=2"])
    with pytest.raises(ConfigError, match=r"dqn.restart.share=0.5 with dqn.self_imitation.share=0.2: .* start and end together"):
        compose_config("train", ["dqn.restart.share=0.5", "dqn.self_imitation.share=0.2"])
    with pytest.raises(ConfigError, match=r"dqn.restart.share=0.5 with dqn.guide.horizon=20: "):
        compose_config("train", ["dqn.restart.share=0.5", "dqn.guide.horizon=20"])
    with pytest.raises(ConfigError, match=r"dqn.restart.share=1.0: no episode would start from a blank canvas"):
        compose_config("train", ["dqn.restart.share=1"])
    with pytest.raises(ConfigError, match=r"dqn.restart.share=1.5: expected a number in \[0, 1\]"):
        compose_config("train", ["dqn.restart.share=1.5"])
    with pytest.raises(ConfigError, match=r"dqn.restart.per_episode=0: expected a number > 0"):
        compose_config("train", ["dqn.restart.per_episode=0"])
    compose_config("train", ["dqn.restart.share=0.5", "+experiment=shipped"])
