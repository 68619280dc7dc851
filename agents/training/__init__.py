"""Population runs: settings, thresholds, the resumable member loop and its files."""

from .config import PopulationConfig
from .run import PopulationRun, member_seed, train_population
from .thresholds import DEFAULT_THRESHOLDS, auto_threshold, default_threshold

__all__ = [
    "DEFAULT_THRESHOLDS",
    "PopulationConfig",
    "PopulationRun",
    "auto_threshold",
    "default_threshold",
    "member_seed",
    "train_population",
]
