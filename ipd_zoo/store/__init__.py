"""The on-disk population store (:class:`Population`), its one-writer lock and its crash-safe writes."""

from .errors import (
    MissingPopulationError,
    OldFormatError,
    PopulationError,
    PopulationLockedError,
    PopulationWriteError,
)
from .population import Member, Population

__all__ = [
    "Member",
    "MissingPopulationError",
    "OldFormatError",
    "Population",
    "PopulationError",
    "PopulationLockedError",
    "PopulationWriteError",
]
