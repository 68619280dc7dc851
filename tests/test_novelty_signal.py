"""``--novelty-signal``: the shaped methods' novelty term from the running uniqueness or from each
step's nearest-peer distance (StepSignals.distance)."""

from __future__ import annotations

import numpy as np
import pytest

from agents.methods import METHODS, MethodContext, ShapingSettings, StepSignals, novelty_input
from agents.training.config import PopulationConfig
from helpers import small_population_config
from ipd_zoo import ConstraintSpec, SocialInfluenceVectorEnv, make_vector_task

REWARD = np.array([1.0, 2.0, 3.0])
RUNNING = np.array([0.9, np.inf, 0.4])
DISTANCE = np.array([0.2, np.nan, 1.5])
STEP = StepSignals.of(REWARD, RUNNING, DISTANCE)


def _hooks(method: str, signal: str, threshold: float = 1.0, **settings):
    entry = METHODS[method]
    options = entry.settings(**settings) if entry.settings else None
    return entry.make_hooks(MethodContext(threshold=threshold, shaping=ShapingSettings(
        weight=2.0, novelty_offset=0.1, novelty_signal=signal), settings=options))


def test_from_step_takes_the_nearest_peer_of_this_step():
    infos = {"uniqueness": np.array([0.5, 0.7]), "peer_distance": np.array([[0.3, 0.1, 0.9], [2.0, 1.5, 4.0]])}
    step = StepSignals.from_step(np.zeros(2), np.zeros(2, bool), np.zeros(2, bool), infos)
    np.testing.assert_array_equal(step.distance, [0.1, 1.5])
    for no_peers in ({"peer_distance": np.zeros((2, 0))}, {}):  # no peers, or not a social env
        step = StepSignals.from_step(np.zeros(2), np.zeros(2, bool), np.zeros(2, bool), no_peers)
        assert np.isnan(step.distance).all()


def test_wsr_and_tnb_pay_the_signal_asked_for():
    (running,) = _hooks("wsr", "running").streams(STEP)
    np.testing.assert_allclose(running, [1.0 + 2.0 * 0.8, 2.0, 3.0 + 2.0 * 0.3])
    (per_step,) = _hooks("wsr", "step").streams(STEP)
    np.testing.assert_allclose(per_step, [1.0 + 2.0 * 0.1, 2.0, 3.0 + 2.0 * 1.4])
    task, nov = _hooks("tnb", "step").streams(STEP)
    np.testing.assert_array_equal(task, REWARD)
    np.testing.assert_allclose(nov, [0.1, 0.0, 1.4])


def test_the_lagrangian_prices_and_measures_the_same_signal():
    hooks = _hooks("lagrangian", "step", threshold=1.0, lagrange_init=0.5, lagrange_lr=0.1)
    (stream,) = hooks.streams(STEP)
    np.testing.assert_allclose(stream, REWARD + 0.5 * np.array([0.2, 0.0, 1.5]))  # its offset is 0
    # violation: the mean of r0 - d over the finite distances, (0.8 - 0.5) / 2
    assert hooks.end_iteration()["lagrange_multiplier"] == pytest.approx(0.5 + 0.1 * 0.15)
    running = _hooks("lagrangian", "running", threshold=1.0, lagrange_init=0.5, lagrange_lr=0.1)
    running.streams(STEP)
    assert running.end_iteration()["lagrange_multiplier"] == pytest.approx(0.5 + 0.1 * (1.0 - 0.65))


def test_a_step_signal_without_distances_adds_nothing():
    step = StepSignals.of(REWARD, RUNNING)  # no distance given
    assert np.isnan(novelty_input(step, "step")).all()
    (stream,) = _hooks("wsr", "step").streams(step)
    np.testing.assert_array_equal(stream, REWARD)
    with pytest.raises(ValueError, match="novelty signal must be one of running, step, got 'mean'"):
        novelty_input(step, "mean")
    with pytest.raises(ValueError, match="novelty_signal must be one of running, step"):
        ShapingSettings(novelty_signal="mean")
    with pytest.raises(ValueError, match="cannot make novelty_signal='step'"):
        METHODS["wsr"].reward_streams(ShapingSettings(novelty_signal="step"))


def test_the_run_config_carries_the_signal_and_old_runs_read_as_running(tmp_path):
    config = small_population_config(tmp_path, method="wsr", novelty_signal="step")
    assert config.validate().shaping(0.7) == ShapingSettings(0.5, 0.0, "step")
    assert config.to_dict()["novelty_signal"] == "step"
    assert PopulationConfig.from_saved({})["novelty_signal"] == "running"
    for method in ("ppo", "ipd"):
        with pytest.raises(ValueError, match=f"--novelty-signal step changes the novelty term of wsr, tnb, "
                                             f"lagrangian; --method {method} has none"):
            small_population_config(tmp_path, method=method, novelty_signal="step").validate()
    with pytest.raises(ValueError, match="--novelty-signal must be one of running, step, got 'mean'"):
        small_population_config(tmp_path, method="wsr", novelty_signal="mean").validate()


def test_a_real_step_gives_each_copy_this_steps_nearest_peer_not_the_running_mean(peers_for):
    """Over steps and episode ends, ``distance`` is ``min_j d_t,j`` and ``U_t`` the minimum over the
    peers of the running means of those same per-peer distances (reset where an episode ends)."""
    peers = peers_for("Hopper-v5", 3, seed=4)
    vec = SocialInfluenceVectorEnv(make_vector_task("Hopper-v5", 2), peers, constraint=ConstraintSpec(threshold=0.3))
    vec.reset(seed=[1, 2])
    rng = np.random.default_rng(0)
    sums, counts, ends, differs = np.zeros((2, 3)), np.zeros(2), 0, False
    for _ in range(120):
        mu = rng.uniform(-1, 1, size=(2, 3)).astype(np.float32)
        _, reward, term, trunc, infos = vec.step(mu, mu)
        step = StepSignals.from_step(reward, term, trunc, infos)
        per_peer = infos["peer_distance"]
        assert per_peer.shape == (2, 3) and np.isfinite(per_peer).all()
        np.testing.assert_array_equal(step.distance, per_peer.min(axis=1))
        sums += per_peer
        counts += 1
        np.testing.assert_allclose(step.uniqueness, (sums / counts[:, None]).min(axis=1), rtol=1e-9)
        differs |= bool(np.abs(step.distance - step.uniqueness).max() > 1e-6)
        done = term | trunc
        sums[done], counts[done] = 0.0, 0
        ends += int(done.sum())
    vec.close()
    assert ends >= 2 and differs  # random actions fall within 120 steps; the two signals part after step 0
