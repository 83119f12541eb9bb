"""Evaluation of a trained agent: Table 3 (similarities, rewards, sketch complexity) and Fig. 5.

``rollout`` runs greedy episodes of a policy on a fixed list of references and records waypoints;
``table3`` aggregates them into the paper's table; ``figures`` draws Fig. 5; ``report`` ties them
together behind :func:`evaluate_agent` (``python -m torchrl_sketch.evaluate``).
"""

from torchrl_sketch.evaluation.report import evaluate_agent
from torchrl_sketch.evaluation.rollout import Episodes, run_episodes

__all__ = ["Episodes", "evaluate_agent", "run_episodes"]
