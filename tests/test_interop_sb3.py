"""Stable-Baselines3 through the registered single-agent id (examples/sb3_learner.py)."""

from __future__ import annotations

import pytest

from interop_common import SETTINGS, assert_semantics, load_example

pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed (pip install -e '.[sb3]')")


@pytest.mark.slow
def test_sb3_learner_keeps_the_semantics():
    example = load_example("sb3_learner")
    report = example.main(example.Args(n_steps=512, **SETTINGS))
    assert_semantics(report)
