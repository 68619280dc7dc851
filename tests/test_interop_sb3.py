"""Stable-Baselines3 through the registered single-agent id (examples/sb3_learner.py)."""

from __future__ import annotations

import pytest

from interop_common import SETTINGS, assert_semantics, load_example

pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed (pip install -e '.[sb3]')")


@pytest.mark.slow
def test_sb3_learner_keeps_the_semantics():
    example = load_example("sb3_learner")
    # SB3's initial deterministic actions lie a little further from the peers': at the common
    # 0.3 the constraint fires only a handful of times in the run, at 0.4 some forty.
    report = example.main(example.Args(n_steps=512, **dict(SETTINGS, threshold=0.4)))
    assert_semantics(report)
