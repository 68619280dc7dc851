"""Tianshou 2 on the native AEC env, peers taking their turns (examples/tianshou_learner.py)."""

from __future__ import annotations

import pytest

from interop_common import SETTINGS, assert_semantics, load_example

pytest.importorskip("tianshou", reason="Tianshou is not installed (pip install -e '.[tianshou]')")


@pytest.mark.slow
def test_tianshou_learner_reward_lands_on_the_learner():
    example = load_example("tianshou_learner")
    report = example.main(example.Args(batch_size=500, **SETTINGS))
    assert_semantics(report)
    # The learner's reward is on the learner's turns (Hopper pays about 1 a step alive)...
    assert report.extra["learner reward on learner turns (sum)"] > 0.5 * report.steps
    # ...and never on a peer's turn, where Tianshou would file it under the wrong agent.
    assert report.extra["learner reward on peer turns (max |r|)"] == 0.0
    # Each stored learner reward is the ParallelEnv's for the same actions (float32 actions).
    assert report.extra["max |stored learner reward - ParallelEnv replay reward|"] < 1e-6
    assert report.extra["stored end flags unlike the replay's"] == 0
