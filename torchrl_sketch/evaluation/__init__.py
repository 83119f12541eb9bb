"""Evaluation of a trained agent: Table 3 (similarities, rewards, sketch complexity) and Fig. 5.

Greedy episodes on a fixed list of references come from :func:`torchrl_sketch.envs.run_episodes`;
``table3`` aggregates them into the paper's table; ``figures`` draws Fig. 5; ``report`` ties them
together behind :func:`evaluate_agent` (``python -m torchrl_sketch.evaluate``); ``layer_changes``
splits a training stage's change to its start network by layer; ``lookahead`` measures what one step
of policy iteration by the agent's own rollouts would add to it, ``advantage_transfer`` whether
that gain survives moving the sketch one pixel, ``shift_consistency`` whether the agent's own moves
and drawings do, and ``label_fit`` how much of a run's demonstrations its agents make.
"""

from torchrl_sketch.evaluation.report import evaluate_agent, write_learning_curve

__all__ = ["evaluate_agent", "write_learning_curve"]
