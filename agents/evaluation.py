"""Kept for programs that import ``agents.evaluation``; the code lives in :mod:`agents.reporting.evaluation`."""

from .reporting.evaluation import (  # noqa: F401
    Evaluation,
    evaluate_policy,
    evaluation_seed,
    mean_pairwise_uniqueness,
    population_uniqueness,
)
