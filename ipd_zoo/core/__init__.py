"""The mathematics of IPD, free of any environment API: action distances, the population
metric and uniqueness (:mod:`~ipd_zoo.core.distances`), the constraint's settings and per-episode
bookkeeping (:mod:`~ipd_zoo.core.constraint`)."""

from .constraint import CONSTRAINTS, VOTE_RULES, ConstraintSpec, ConstraintStep, UniquenessConstraint
from .distances import action_distance, population_distance, tv_distance, uniqueness, uniqueness_matrix

__all__ = [
    "CONSTRAINTS",
    "ConstraintSpec",
    "VOTE_RULES",
    "ConstraintStep",
    "UniquenessConstraint",
    "action_distance",
    "population_distance",
    "tv_distance",
    "uniqueness",
    "uniqueness_matrix",
]
