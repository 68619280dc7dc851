"""What a trained population looks like: deterministic evaluation, uniqueness by action and by
state, gait descriptors, the training-curve measures and the run's summary. Training uses these
(evaluation at freeze, ``summary.json``, the checkpoint score); the report reads them back.

A new measure goes here.
"""

from .rollouts import Evaluation, evaluate_policy, evaluation_seed, mean_pairwise_uniqueness, population_uniqueness
from .summary import summarise, summary_table

__all__ = [
    "Evaluation",
    "evaluate_policy",
    "evaluation_seed",
    "mean_pairwise_uniqueness",
    "population_uniqueness",
    "summarise",
    "summary_table",
]
