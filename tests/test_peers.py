"""Frozen peers: torch conversion, exact normalisation/clipping in the stacked path, batching."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn as nn

from ipd_zoo import LEARNER, FrozenMLP, PeerGroup, as_peer, parallel_env
from ipd_zoo.peers.frozen import CallablePeer, TorchPeer

# Peer evaluation must be numerically clean: an overflow or 0/0 in the stacked path is a bug.
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

OBS, ACT = 7, 3


def torch_actor(seed, dtype=torch.float32, hidden=(32, 10)):
    torch.manual_seed(seed)
    sizes = (OBS, *hidden, ACT)
    layers = []
    for i, o in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(i, o), nn.Tanh()]
    return nn.Sequential(*layers).to(dtype)


def torch_out(module, obs):
    dtype = next(module.parameters()).dtype
    with torch.no_grad():
        return module(torch.as_tensor(obs, dtype=dtype)).double().numpy()


# ---------------------------------------------------------------------- torch conversion
@pytest.mark.parametrize("dtype, tol", [(torch.float32, 1e-5), (torch.float64, 1e-12)])
def test_frozen_mlp_matches_the_torch_actor(dtype, tol):
    module = torch_actor(0, dtype)
    peer = as_peer(module)
    assert isinstance(peer, FrozenMLP)
    assert peer.layer_sizes == (OBS, 32, 10, ACT) and peer.activations == ("tanh",) * 3
    obs = np.random.default_rng(0).normal(scale=2.0, size=(64, OBS))
    np.testing.assert_allclose(peer(obs), torch_out(module, obs), atol=tol, rtol=0)
    # and inside a PeerGroup (the stacked path)
    group = PeerGroup([module, torch_actor(1, dtype)], OBS, ACT)
    out = group(obs)
    np.testing.assert_allclose(out[0], torch_out(module, obs), atol=tol, rtol=0)
    np.testing.assert_allclose(out[1], torch_out(torch_actor(1, dtype), obs), atol=tol, rtol=0)


def test_from_torch_with_normalisation_and_linear_output():
    """obs normalisation is applied before the module; a final Linear gets 'identity'; a
    Linear followed directly by a Linear gets 'identity' in between."""
    torch.manual_seed(3)
    module = nn.Sequential(nn.Linear(OBS, 5), nn.Linear(5, 8), nn.ReLU(), nn.Linear(8, ACT)).double()
    rng = np.random.default_rng(1)
    mean, std = rng.normal(size=OBS), rng.uniform(0.5, 2.0, size=OBS)
    peer = FrozenMLP.from_torch(module, obs_mean=mean, obs_std=std, obs_clip=1.5)
    assert peer.activations == ("identity", "relu", "identity")
    obs = rng.normal(scale=3.0, size=(32, OBS))
    z = np.clip((obs - mean) / std, -1.5, 1.5)
    np.testing.assert_allclose(peer(obs), torch_out(module, z), atol=1e-12)


def test_frozen_mlp_is_a_copy_of_its_source():
    module = torch_actor(4)
    peer = as_peer(module)
    obs = np.ones((2, OBS))
    before = peer(obs)
    with torch.no_grad():
        module[0].weight.add_(1.0)
    np.testing.assert_array_equal(peer(obs), before)
    with pytest.raises(ValueError):
        peer.weights[0][0, 0] = 1.0  # read-only


# ---------------------------------------------------------------------- stacked == per-peer
def _variants(make_mlp):
    """Same architecture, different normalisation modes: clip 0.5, clip 3, no clip, none at all."""
    return [
        make_mlp(10, OBS, ACT, hidden=(8,), obs_clip=0.5),
        make_mlp(11, OBS, ACT, hidden=(8,), obs_clip=3.0),
        make_mlp(12, OBS, ACT, hidden=(8,), obs_clip=None),
        make_mlp(13, OBS, ACT, hidden=(8,), normalised=False),
    ]


def _unclipped(peer: FrozenMLP) -> FrozenMLP:
    return FrozenMLP(peer.weights, peer.biases, peer.activations, peer.obs_mean, peer.obs_std, None,
                     peer.action_scale, peer.action_offset)


def test_stacked_path_is_exact_with_and_without_clipping(make_mlp):
    peers = _variants(make_mlp)
    group = PeerGroup(peers, OBS, ACT)
    assert group.num_batched_calls == 1
    clip_peer = peers[0]
    rng = np.random.default_rng(0)
    # inside every peer's clipping window: |obs - mean| / std < 0.5 for the tightest peer
    inside = clip_peer.obs_mean + clip_peer.obs_std * rng.uniform(-0.2, 0.2, size=(16, OBS))
    for p in peers[:2]:
        assert np.all(np.abs((inside - p.obs_mean) / p.obs_std) < p.obs_clip)
    # far outside: clipping changes the output of the clipping peers
    outside = rng.normal(scale=10.0, size=(16, OBS))
    mixed = np.concatenate([inside[:3], outside[:1]])  # one row clips: the whole batch must be exact
    for obs, clips in ((inside, False), (outside, True), (mixed, True), (outside[:1], True), (inside[:1], False)):
        out = group(obs)
        assert out.shape == (4, obs.shape[0], ACT)
        for j, peer in enumerate(peers):
            np.testing.assert_allclose(out[j], peer(obs), atol=1e-12, rtol=0)
        differs = not np.allclose(clip_peer(obs), _unclipped(clip_peer)(obs), atol=1e-9)
        assert differs is clips  # the batch really does (or does not) trigger clipping


def test_clipping_is_applied_per_peer_with_its_own_statistics(make_mlp):
    """Same statistics, clip 0.5 vs clip 3: a row at z = 1 is clipped by one peer only."""
    base = make_mlp(14, OBS, ACT, hidden=(8,), obs_clip=0.5)
    other = make_mlp(15, OBS, ACT, hidden=(8,))
    tight = base
    loose = FrozenMLP(other.weights, other.biases, other.activations, base.obs_mean, base.obs_std, 3.0)
    plain = FrozenMLP(other.weights, other.biases, other.activations)  # no normalisation at all
    group = PeerGroup([tight, loose, plain], OBS, ACT)
    assert group.num_batched_calls == 1
    obs = (base.obs_mean + base.obs_std * 1.0)[None]  # z = 1 for both normalising peers
    out = group(obs)
    # tight sees z clipped to 0.5, loose sees z = 1 unclipped, plain sees the raw observation
    np.testing.assert_allclose(out[0], _unclipped(tight)(base.obs_mean[None] + 0.5 * base.obs_std), atol=1e-12)
    np.testing.assert_allclose(out[1], _unclipped(loose)(obs), atol=1e-12)
    np.testing.assert_allclose(out[2], plain(obs), atol=1e-12)
    assert not np.allclose(out[0], _unclipped(tight)(obs))


@pytest.mark.parametrize("gap", [10.0, 2.0], ids=["disjoint", "touching"])
def test_clipping_windows_that_do_not_overlap(make_mlp, gap):
    """Peer A clips outside mean_A +- 1 std, peer B outside mean_B +- 1 std, with the windows
    disjoint (or touching at one point): every observation is clipped by some peer, so the
    stacked path must never use the folded (unclipped) shortcut."""
    a = make_mlp(40, OBS, ACT, hidden=(8,))
    b = make_mlp(41, OBS, ACT, hidden=(8,))
    std = np.ones(OBS)
    pa = FrozenMLP(a.weights, a.biases, a.activations, np.zeros(OBS), std, 1.0)
    pb = FrozenMLP(b.weights, b.biases, b.activations, np.full(OBS, gap), std, 1.0)
    group = PeerGroup([pa, pb], OBS, ACT)
    assert group.num_batched_calls == 1
    rng = np.random.default_rng(3)
    batches = [np.zeros((1, OBS)), np.full((1, OBS), gap / 2), np.full((1, OBS), gap), rng.uniform(-1, gap + 1, (8, OBS))]
    for obs in batches:
        out = group(obs)
        np.testing.assert_allclose(out[0], pa(obs), atol=1e-12)
        np.testing.assert_allclose(out[1], pb(obs), atol=1e-12)


def test_peers_of_different_architectures_in_one_group(make_mlp):
    peers = [
        make_mlp(20, OBS, ACT, hidden=(8,)),
        make_mlp(21, OBS, ACT, hidden=(16,), obs_clip=0.5),
        lambda obs: np.tanh(obs[:, :ACT] * 0.5),  # plain callable
        make_mlp(22, OBS, ACT, hidden=(8,), obs_clip=0.5),  # stacks with peer 0
        make_mlp(23, OBS, ACT, hidden=(4, 4)),
        make_mlp(24, OBS, ACT, hidden=(8,), action_scale=[1.0, 2.0, 0.5]),  # scaled: own stack
    ]
    group = PeerGroup(peers, OBS, ACT)
    assert group.num_batched_calls == 5  # (8,), (16,), callable, (4, 4), (8,)+scale
    for obs in (np.random.default_rng(1).normal(scale=s, size=(9, OBS)) for s in (0.1, 5.0)):
        out = group(obs)
        for j, peer in enumerate(group.peers):
            np.testing.assert_allclose(out[j], peer(obs), atol=1e-12, rtol=0)
        np.testing.assert_allclose(out[2], np.tanh(obs[:, :ACT] * 0.5))


def test_nine_same_architecture_peers_cost_one_call(make_mlp):
    peers = [make_mlp(30 + j, OBS, ACT, hidden=(32, 10), obs_clip=[None, 4.0, 1.0][j % 3]) for j in range(9)]
    group = PeerGroup(peers, OBS, ACT)
    assert len(group) == 9 and group.num_batched_calls == 1
    obs = np.random.default_rng(2).normal(scale=3.0, size=(5, OBS))
    out = group(obs)
    for j, peer in enumerate(peers):
        np.testing.assert_allclose(out[j], peer(obs), atol=1e-12, rtol=0)
    # the same nine peers as torch modules are converted and stacked as well
    assert PeerGroup([torch_actor(j) for j in range(9)], OBS, ACT).num_batched_calls == 1


# ---------------------------------------------------------------------- other peer kinds
class Residual(nn.Module):
    """Not an nn.Sequential MLP: evaluated by TorchPeer."""

    def __init__(self):
        super().__init__()
        self.lin = nn.Linear(2, 2)

    def forward(self, x):
        return torch.tanh(self.lin(x) + x)


def test_non_mlp_torch_module_and_plain_callable_as_peers(tiny):
    torch.manual_seed(0)
    module = Residual()
    peer = as_peer(module)
    assert isinstance(peer, TorchPeer)
    assert isinstance(as_peer(nn.Sequential(nn.Linear(2, 2), nn.LayerNorm(2))), TorchPeer)

    def fn(obs):
        return np.tile([0.0, 1.0], (len(obs), 1))

    assert isinstance(as_peer(fn), CallablePeer)
    with pytest.raises(TypeError, match="must be callable"):
        as_peer(42)

    par = parallel_env(tiny(), [module, fn], threshold=0.1)
    assert par.peers[0] is not None and isinstance(par.peers[0], TorchPeer)
    obs, _ = par.reset(seed=0)
    mu = np.array([0.25, -0.5])
    _, _, _, _, infos = par.step({LEARNER: mu})
    expected0 = np.linalg.norm(torch_out(module, obs[LEARNER][None])[0] - mu)
    assert infos["peer_0"]["distance"] == pytest.approx(expected0, abs=1e-6)
    assert infos["peer_1"]["distance"] == pytest.approx(np.hypot(0.25, 1.5), abs=1e-12)


def test_plain_callable_peer_on_a_mujoco_task(peers_for):
    frozen = peers_for("Hopper-v5", 1)[0]
    par = parallel_env("Hopper-v5", [frozen, lambda obs: frozen(obs)], threshold=0.1)
    par.reset(seed=0)
    for _ in range(5):
        _, _, _, _, infos = par.step({LEARNER: np.full(3, 0.1, dtype=np.float32)})
        assert infos["peer_0"]["distance"] == pytest.approx(infos["peer_1"]["distance"], abs=1e-12)
        assert infos["peer_0"]["distance"] > 0
