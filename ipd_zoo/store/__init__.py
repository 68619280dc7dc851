"""The on-disk population store (:class:`Population`) and its crash-safe writes."""

from .population import Member, Population, PopulationError

__all__ = ["Member", "Population", "PopulationError"]
