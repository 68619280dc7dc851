"""Where every member's training seed comes from (one rule each, written down once).

* A population run with ``--seed k`` trains member ``i`` at ``k * 1000 + i``
  (:func:`member_seed`); ``train_population.py --seed k`` keeps this rule.
* A member trained again under ``--retry-below`` trains attempt ``a >= 1`` at
  :func:`attempt_seed` of its member seed (attempt 0 is the member seed itself).
* In a grid (``ipd-reproduce --seed k``) the plain-PPO baseline of each task keeps run seed
  ``k``; every other population gets a run seed of its own, :func:`population_seed` of the grid
  seed, the task, the method and the sweep cell, so no two populations of a grid train a member
  at the same seed (before, WSR's member 0 was PPO's member 0).
"""

from __future__ import annotations

import hashlib

__all__ = ["MEMBER_STRIDE", "POPULATION_SEEDS", "attempt_seed", "member_seed", "population_seed"]

#: Member ``i`` of a run seeded ``k`` trains at ``k * MEMBER_STRIDE + i`` (so up to 1000 members never overlap).
MEMBER_STRIDE = 1000
#: Derived run seeds lie in ``[1, POPULATION_SEEDS)``: far from the small seeds people type, and
#: small enough that ``seed * 1000 * 100_003`` (the env reset seed) stays a 64-bit integer.
POPULATION_SEEDS = 2**31


def member_seed(run_seed: int, index: int) -> int:
    """The training seed of member ``index``: ``run_seed * 1000 + index``.

    :param run_seed: the population's run seed (``--seed``).
    :param index: the member's index, 0-based.
    """
    return run_seed * MEMBER_STRIDE + index


def population_seed(grid_seed: int, task: str, method: str, cell: str = "") -> int:
    """The run seed of one population of a grid: the first 8 bytes of
    ``sha256("ipd-zoo grid seed/<grid_seed>/<task>/<method>/<cell>")`` as an integer, modulo
    :data:`POPULATION_SEEDS` (0 is moved to 1).

    Deterministic (the same grid resumes with the same seeds) and spread out, so the members of
    different populations do not coincide; :func:`~agents.reproduction.grid.resolve_grid` also
    checks that no two populations of one grid share a run seed.

    :param grid_seed: ``ipd-reproduce --seed``.
    :param task: the Gymnasium id, e.g. ``Hopper-v5``.
    :param method: ``ipd``, ``wsr``, ``tnb`` (the ``ppo`` baseline keeps the grid seed itself).
    :param cell: the sweep cell, e.g. ``r0=0.6,tS=100`` (empty for a grid without a sweep).
    """
    key = f"ipd-zoo grid seed/{grid_seed}/{task}/{method}/{cell}".encode()
    value = int.from_bytes(hashlib.sha256(key).digest()[:8], "big") % POPULATION_SEEDS
    return value or 1


def attempt_seed(seed: int, attempt: int) -> int:
    """The training seed of a member's attempt ``attempt`` (``--retry-below``): ``seed`` itself for
    the first, then the first 8 bytes of ``sha256("ipd-zoo attempt/<seed>/<attempt>")`` modulo
    :data:`POPULATION_SEEDS` * :data:`MEMBER_STRIDE`, so a retried member meets no other member's seed
    of the usual small run seeds.

    :param seed: the member's seed (:func:`member_seed`).
    :param attempt: 0, 1, ...
    """
    if attempt == 0:
        return seed
    key = f"ipd-zoo attempt/{seed}/{attempt}".encode()
    return int.from_bytes(hashlib.sha256(key).digest()[:8], "big") % (POPULATION_SEEDS * MEMBER_STRIDE)
