"""RLlib PPO (new API stack) on the learner-only ParallelEnv (examples/rllib_learner.py)."""

from __future__ import annotations

import pytest

from interop_common import SETTINGS, assert_semantics, load_example

pytest.importorskip("ray.rllib", reason="RLlib is not installed (pip install -e '.[rllib]')")


@pytest.mark.slow
def test_rllib_learner_keeps_the_semantics():
    example = load_example("rllib_learner")
    # RLlib's initial deterministic actions lie further from the peers': at the common 0.3
    # the constraint never fires within the run, so this test uses 0.5.
    report = example.main(example.Args(batch_size=500, **dict(SETTINGS, threshold=0.5)))
    assert_semantics(report)
