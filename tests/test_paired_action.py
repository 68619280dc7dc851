"""Issue 19 item 7: ``paired_action=True``, the channel for libraries whose envs run in other
processes (AgileRL, RLlib's env runners...): the learner's action is ``[executed,
deterministic]``, the first half steps the task and the second is compared with the peers, in
every per-agent view."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test

from ipd_zoo import LEARNER, ConstraintSpec, ExternalPeer, env, learner_env, paired_action_space, parallel_env

HOPPER = "Hopper-v5"


def test_the_learner_space_is_twice_the_task_and_the_peers_keep_theirs(peers_for):
    par = parallel_env(HOPPER, peers_for(HOPPER, 2), threshold=0.5, paired_action=True)
    space = par.action_space(LEARNER)
    task = par.task.action_space
    assert space.shape == (6,) and space.dtype == task.dtype
    np.testing.assert_array_equal(space.low, np.concatenate([task.low, task.low]))
    np.testing.assert_array_equal(space.high, np.concatenate([task.high, task.high]))
    assert space == paired_action_space(task)
    assert par.action_space("peer_0") == task and par.action_space("peer_1") == task
    assert env(HOPPER, peers_for(HOPPER, 1), threshold=0.5, paired_action=True).action_space(LEARNER).shape == (6,)
    assert learner_env(HOPPER, peers_for(HOPPER, 1), threshold=0.5, paired_action=True).action_space.shape == (6,)


def test_the_carried_half_is_compared_and_the_executed_half_steps(peers_for):
    """The same episode as passing ``deterministic_action=`` with the plain action, bit for bit,
    with no warning about comparing the executed action."""
    peers = peers_for(HOPPER, 2)
    rng = np.random.default_rng(0)
    executed = rng.uniform(-1, 1, size=(8, 3))
    deterministic = rng.uniform(-1, 1, size=(8, 3))
    plain = parallel_env(HOPPER, peers, threshold=0.5)
    paired = parallel_env(HOPPER, peers, threshold=0.5, paired_action=True)
    plain.reset(seed=3)
    paired.reset(seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "executed action is compared" warning
        for a, mu in zip(executed, deterministic):
            out_plain = plain.step({LEARNER: a}, deterministic_action=mu)
            out_paired = paired.step({LEARNER: np.concatenate([a, mu])})
            np.testing.assert_array_equal(out_plain[0][LEARNER], out_paired[0][LEARNER])
            assert out_plain[1] == out_paired[1]
            for agent in ("peer_0", "peer_1"):
                assert out_plain[4][agent]["distance"] == out_paired[4][agent]["distance"]
                # the distance is to the carried half, not to the executed one
                assert out_paired[4][agent]["distance"] == pytest.approx(np.linalg.norm(out_paired[4][agent]["action"] - mu))
            assert out_plain[4][LEARNER]["uniqueness"] == out_paired[4][LEARNER]["uniqueness"]


def test_every_per_agent_view_takes_the_pair():
    """AEC and single-agent views: the distance is to the carried deterministic half."""
    peer = lambda obs: np.zeros((len(obs), 3))  # noqa: E731
    pair = np.array([0.9, 0.9, 0.9, 0.0, 0.0, 0.5])
    aec = env(HOPPER, [peer], threshold=0.5, paired_action=True)
    aec.reset(seed=0)
    aec.step(None)  # peer_0's turn
    aec.step(pair)  # the learner's
    assert aec.infos["peer_0"]["distance"] == 0.5
    single = learner_env(HOPPER, [peer], threshold=0.5, paired_action=True)
    single.reset(seed=0)
    assert single.step(pair)[4]["peers"]["distance"][0] == 0.5
    learner_only = parallel_env(HOPPER, [peer], threshold=0.5, paired_action=True, peers_as_agents=False)
    learner_only.reset(seed=0)
    assert learner_only.step({LEARNER: pair})[4][LEARNER]["peers"]["distance"][0] == 0.5


@pytest.mark.parametrize(
    "action, kwargs, match",
    [
        (np.zeros(3), {}, r"learner's action has shape \(3,\), expected \(6,\)"),
        (np.zeros(7), {}, r"learner's action has shape \(7,\), expected \(6,\)"),
        (np.array([0, 0, 0, 0, np.nan, 0]), {}, "learner's action contains NaN or infinite"),
        (np.zeros(6), {"deterministic_action": np.zeros(3)}, "do not also use deterministic_action="),
    ],
)
def test_a_bad_pair_is_refused_before_the_physics_moves(action, kwargs, match):
    par = parallel_env(HOPPER, [lambda obs: np.zeros((len(obs), 3))], threshold=0.5, paired_action=True)
    par.reset(seed=0)
    clock = float(par.task.unwrapped.data.time)
    with pytest.raises(ValueError, match=match):
        par.step({LEARNER: action}, **kwargs)
    assert float(par.task.unwrapped.data.time) == clock
    par.step({LEARNER: np.zeros(6)})  # and a good pair still works


def test_the_other_ways_of_giving_the_deterministic_action_are_refused(tiny):
    peer = lambda obs: np.zeros((len(obs), 2))  # noqa: E731
    with pytest.raises(ValueError, match="do not also use learner_policy"):
        parallel_env(tiny(), [peer], threshold=0.5, paired_action=True, learner_policy="executed")
    par = parallel_env(tiny(), [peer], threshold=0.5, paired_action=True)
    with pytest.raises(ValueError, match="do not also use set_deterministic_action"):
        par.set_deterministic_action(np.zeros(2))
    with pytest.raises(ValueError, match="do not also use a learner_policy"):
        par.set_learner_policy(lambda obs: np.zeros(2))
    with pytest.raises(ValueError, match="paired_action=True needs a Box action space"):
        parallel_env("CartPole-v1", paired_action=True)


@pytest.mark.parametrize("threshold", [0.0, 10.0], ids=["never-fires", "fires-at-tS"])
def test_pettingzoo_and_gymnasium_checkers_pass_in_paired_mode(peers_for, threshold):
    peers = [*peers_for(HOPPER, 1)]
    kwargs = dict(constraint=ConstraintSpec(threshold=threshold, start_step=5), paired_action=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checkers' naming and unbounded-observation notes
        parallel_api_test(parallel_env(HOPPER, peers, **kwargs), num_cycles=40)
        api_test(env(HOPPER, peers, **kwargs), num_cycles=20)
        api_test(env(HOPPER, [*peers, ExternalPeer()], **kwargs), num_cycles=10)
        check_env(learner_env(HOPPER, peers, **kwargs), skip_render_check=True)
