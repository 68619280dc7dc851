"""TorchRL's PettingZooWrapper with a learner group and a peer group (examples/torchrl_learner.py)."""

from __future__ import annotations

import pytest

from interop_common import SETTINGS, assert_semantics, load_example

pytest.importorskip("torchrl", reason="TorchRL is not installed (pip install -e '.[torchrl]')")


@pytest.mark.slow
def test_torchrl_learner_keeps_the_semantics():
    example = load_example("torchrl_learner")
    report = example.main(example.Args(batch_size=500, **SETTINGS))
    # TorchRL stores infos as float32, and its peer group sends zeros the env must ignore:
    # a peer action that is not the frozen peer's own would be off by far more than this.
    assert_semantics(report, distance_tol=1e-5)
