"""The mathematics of IPD, free of any environment API: the one registry of distance metrics
(:mod:`~ipd_zoo.core.metrics`), action distances, the population metric and uniqueness
(:mod:`~ipd_zoo.core.distances`), the constraint's settings and per-episode bookkeeping
(:mod:`~ipd_zoo.core.constraint`)."""

from .constraint import CONSTRAINTS, VOTE_RULES, ConstraintSpec, ConstraintStep, UniquenessConstraint
from .distances import action_distance, population_distance, tv_distance, uniqueness, uniqueness_matrix
from .metrics import Metric, get_metric, metric_names, register_metric, unregister_metric

__all__ = [
    "CONSTRAINTS",
    "ConstraintSpec",
    "VOTE_RULES",
    "ConstraintStep",
    "Metric",
    "UniquenessConstraint",
    "action_distance",
    "get_metric",
    "metric_names",
    "population_distance",
    "register_metric",
    "tv_distance",
    "uniqueness",
    "uniqueness_matrix",
    "unregister_metric",
]
