"""check_peer: each kind of broken peer is named; a good one passes silently."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch.nn as nn

from ipd_zoo import check_peer

TASK = "Hopper-v5"  # observations (11,), actions (3,) in [-1, 1]


def test_good_peers_pass(make_mlp):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_peer(make_mlp(0, 11, 3), TASK)
        check_peer(nn.Sequential(nn.Linear(11, 8), nn.Tanh(), nn.Linear(8, 3), nn.Tanh()), TASK)
        check_peer(lambda obs: np.tanh(obs[:, :3]), TASK)


@pytest.mark.parametrize(
    "peer, message",
    [
        (lambda obs: np.zeros((len(obs), 4)), "returned shape"),
        (lambda obs: np.full((len(obs), 3), np.nan), "NaN or infinite"),
        (lambda obs: np.random.uniform(-1, 1, (len(obs), 3)), "not deterministic"),
        (lambda obs: np.tanh(obs[:, :3] - obs[:, :3].mean(0)), "depends on the rest of the batch"),
        (lambda obs: obs[:, 999], "failed on a"),
    ],
)
def test_broken_peers_are_named(peer, message):
    with pytest.raises(ValueError, match=message):
        check_peer(peer, TASK)


def test_out_of_bounds_actions_warn():
    with pytest.warns(UserWarning, match="outside the task's action bounds"):
        check_peer(lambda obs: 5.0 + 0.0 * obs[:, :3], TASK)
