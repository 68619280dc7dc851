"""The per-step shortcuts of issue 8 compute what the plain formulations compute, bit for bit.

Each shortcut in the step path (the clip-window test as one comparison, in-place clipping, the
one-reshape layout for a single observation, the finiteness test of actions) is checked here
against the formulation it replaced; ``benchmarks/ab_env_step.py`` checks whole episodes
against an older checkout.
"""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest

from ipd_zoo import LEARNER, PeerGroup, SocialInfluenceVectorEnv, make_vector_task, parallel_env
from ipd_zoo.envs.checks import check_box_action
from ipd_zoo.peers.frozen import _largest_within

OBS, ACT = 11, 3


def test_window_threshold_decides_as_the_product_does():
    """``v > t`` with ``t = _largest_within(inv)`` is ``v * inv > 1.0`` for every ``v >= 0``,
    at the boundary (one ulp either side) as well as far from it."""
    rng = np.random.default_rng(0)
    inv = np.concatenate([rng.random(2000) * 10.0 ** rng.uniform(-30, 30, 2000), [0.0, 1.0, 2.0, 0.1, 3.0]])
    t = _largest_within(inv)
    finite_t = np.where(np.isfinite(t), t, 1e300)
    candidates = [
        finite_t,
        np.nextafter(finite_t, np.inf),
        np.nextafter(finite_t, 0.0),
        finite_t * rng.uniform(0.0, 2.0, size=t.shape),
        np.zeros_like(t),
    ]
    for v in candidates:
        np.testing.assert_array_equal(v > t, v * inv > 1.0)
    assert np.isinf(t[inv == 0]).all()  # dimensions nobody clips never trigger the exact path


def _peers(make_mlp, clip: float) -> list:
    return [make_mlp(20 + j, OBS, ACT, hidden=(16, 8), obs_clip=clip) for j in range(5)]


@pytest.mark.parametrize("batch", [1, 4])
def test_exact_path_is_each_peers_own_computation(make_mlp, batch):
    """Observations that clip: the stacked exact path (clipping in place) gives each peer's own
    ``FrozenMLP`` output exactly, for one observation and for a batch."""
    peers = _peers(make_mlp, clip=0.5)
    group = PeerGroup(peers, OBS, ACT)
    obs = np.random.default_rng(1).normal(scale=10.0, size=(batch, OBS))
    out = group(obs)
    for j, peer in enumerate(peers):
        np.testing.assert_array_equal(out[j], peer(obs))


def test_one_observation_layout_equals_the_batch_layout(make_mlp):
    """Inside every window (the folded path), the ``(M, 1, H)`` reshape used for one observation
    gives the same bits as the general ``(B, M, H) -> (M, B, H)`` transpose."""
    peers = _peers(make_mlp, clip=50.0)
    group = PeerGroup(peers, OBS, ACT)
    stack = group.evaluate
    obs = np.stack([p.obs_mean for p in peers]).mean(axis=0)[None]
    assert not np.count_nonzero(np.abs(obs - stack.safe_centre) > stack.safe_reach)  # folded
    h = obs @ stack.w0 + stack.b0
    h = np.tanh(h.reshape(1, len(peers), stack.hidden0).transpose(1, 0, 2))
    for w, b in zip(stack.ws, stack.bs):
        h = np.tanh(np.matmul(h, w) + b)
    np.testing.assert_array_equal(group(obs), h)


@pytest.mark.parametrize("dtype", [np.float16, np.float32, np.float64])
@pytest.mark.parametrize("shape", [(ACT,), (2, ACT)])
def test_box_check_rejects_non_finite_and_accepts_huge_values_quietly(dtype, shape):
    finfo = np.finfo(dtype)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning on huge finite entries, none on the way to an error
        ok = np.full(shape, finfo.max, dtype=dtype)
        assert check_box_action(ok, shape, "x") is ok
        for bad in (np.nan, np.inf, -np.inf):
            action = np.zeros(shape, dtype=dtype)
            action.flat[-1] = bad
            with pytest.raises(ValueError, match="x contains NaN or infinite values"):
                check_box_action(action, shape, "x")
    assert check_box_action(np.arange(ACT), (ACT,), "x").dtype.kind == "i"


def test_returned_objects_survive_later_steps(peers_for):
    """What one step returns (observations, per-peer actions, info arrays) is not changed by the
    steps after it: nothing returned is a view of the env's buffers."""
    peers = peers_for("Hopper-v5", 3)
    rng = np.random.default_rng(2)
    views = [
        parallel_env("Hopper-v5", peers, threshold=0.3),
        parallel_env("Hopper-v5", peers, threshold=0.3, peers_as_agents=False),
    ]
    for env in views:
        kept = [env.reset(seed=0)]
        snapshots = [copy.deepcopy(kept[0])]
        for _ in range(5):
            a = rng.uniform(-1, 1, ACT)
            out = env.step({LEARNER: a}, deterministic_action=a)
            kept.append(out)
            snapshots.append(copy.deepcopy(out))
        for out, snap in zip(kept, snapshots):
            _assert_same(out, snap)
        env.close()
    vec = SocialInfluenceVectorEnv(make_vector_task("Hopper-v5", 2), peers, threshold=0.3)
    vec.reset(seed=0)
    kept, snapshots = [], []
    for _ in range(5):
        a = rng.uniform(-1, 1, (2, ACT))
        out = vec.step(a, a)
        kept.append(out)
        snapshots.append(copy.deepcopy(out))
    for out, snap in zip(kept, snapshots):
        _assert_same(out, snap)
    vec.close()


def _assert_same(a, b) -> None:
    if isinstance(a, dict):
        assert list(a) == list(b)
        for key in a:
            _assert_same(a[key], b[key])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _assert_same(x, y)
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b or (a != a and b != b)
