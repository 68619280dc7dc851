"""What a trained population looks like: deterministic evaluation, uniqueness figures, the run's summary."""

from .evaluation import Evaluation, evaluate_policy, evaluation_seed, mean_pairwise_uniqueness, population_uniqueness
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
