"""Bad input is refused with a clear error that names the problem, before it reaches the task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from ipd_zoo import LEARNER, ConstraintSpec, ExternalPeer, parallel_env


@pytest.fixture
def hopper(peers_for):
    """A Hopper ParallelEnv with a held peer and a caller-run one, reset; plus a probe of its MuJoCo clock."""
    par = parallel_env("Hopper-v5", [*peers_for("Hopper-v5", 1), ExternalPeer()], threshold=0.5)
    par.reset(seed=0)
    data = par.task.unwrapped.data
    yield par, lambda: (float(data.time), data.qpos.copy())
    par.close()


GOOD = np.zeros(3, dtype=np.float32)
EXT = {"peer_1": GOOD}  # peer_1 is an ExternalPeer: every step supplies its action

BAD_STEPS = [
    # (actions, step kwargs, exception, message)
    ({LEARNER: GOOD, "peer_7": GOOD}, {}, ValueError, r"unknown agent\(s\) \['peer_7'\]"),
    ({LEARNER: GOOD, "bob": GOOD}, {}, ValueError, r"unknown agent\(s\) \['bob'\]"),
    ({"peer_0": GOOD}, {}, ValueError, "actions has no entry for 'learner'"),
    ({}, {}, ValueError, "actions has no entry for 'learner'"),
    ([GOOD], {}, TypeError, "actions must be a dict keyed by agent name"),
    ({LEARNER: np.zeros(4)}, {}, ValueError, r"learner's action has shape \(4,\), expected \(3,\)"),
    ({LEARNER: np.zeros((1, 3))}, {}, ValueError, r"learner's action has shape \(1, 3\), expected \(3,\)"),
    ({LEARNER: 0.5}, {}, ValueError, r"learner's action has shape \(\), expected \(3,\)"),
    ({LEARNER: ["a", "b", "c"]}, {}, TypeError, "learner's action must be numeric, got dtype <U1"),
    ({LEARNER: np.array([None] * 3)}, {}, TypeError, "learner's action must be numeric"),
    ({LEARNER: np.array([0.0, np.nan, 0.0])}, {}, ValueError, "learner's action contains NaN or infinite"),
    ({LEARNER: np.array([0.0, np.inf, 0.0])}, {}, ValueError, "learner's action contains NaN or infinite"),
    ({LEARNER: np.array([-np.inf, 0.0, 0.0])}, {}, ValueError, "learner's action contains NaN or infinite"),
    ({LEARNER: GOOD}, {"deterministic_action": np.array([np.nan, 0, 0])}, ValueError,
     "deterministic action contains NaN or infinite"),
    ({LEARNER: GOOD}, {"deterministic_action": np.zeros(2)}, ValueError,
     r"deterministic action has shape \(2,\), expected \(3,\)"),
    ({LEARNER: GOOD}, {"deterministic_action": ["x"] * 3}, TypeError, "deterministic action must be numeric"),
    ({LEARNER: GOOD, "peer_1": np.zeros(5)}, {}, ValueError, r"peer_1's action has shape \(5,\), expected \(3,\)"),
    ({LEARNER: GOOD, "peer_1": np.array([np.nan] * 3)}, {}, ValueError, "peer_1's action contains NaN"),
    ({LEARNER: GOOD, "peer_1": ["a"] * 3}, {}, TypeError, "peer_1's action must be numeric"),
    ({LEARNER: GOOD, "peer_1": None}, {}, ValueError, "peer_1 is an ExternalPeer: its action must be supplied"),
    ({LEARNER: GOOD}, {}, ValueError, "peer_1 is an ExternalPeer: its action must be supplied"),
]


@pytest.mark.parametrize("actions, kwargs, exc, match", BAD_STEPS)
def test_bad_step_raises_before_the_physics_moves(hopper, actions, kwargs, exc, match):
    par, clock = hopper
    before = clock()
    with pytest.raises(exc, match=match):
        par.step(actions, **kwargs)
    after = clock()
    assert after[0] == before[0] and np.array_equal(after[1], before[1])  # MuJoCo did not step
    assert par.agents == par.possible_agents  # the episode goes on
    par.step({LEARNER: GOOD, **EXT})  # and a good step still works


def test_a_failed_step_leaves_no_trace(tiny, const_peer):
    """A refused step changes nothing: the pending deterministic action and the running
    statistics are as they were, so the next good step is the one that would have happened."""
    par = parallel_env(tiny(), [const_peer([0.0, 0.0]), ExternalPeer()], threshold=0.1)
    par.reset(seed=0)
    par.set_deterministic_action([0.375, 0.5])
    with pytest.raises(ValueError, match="peer_1 is an ExternalPeer"):
        par.step({LEARNER: np.array([3.0, 4.0])})
    with pytest.raises(ValueError, match="peer_1's action contains NaN"):
        par.step({LEARNER: np.array([3.0, 4.0]), "peer_1": np.array([np.nan, 0.0])})
    assert par.task.num_steps == 0
    _, _, _, _, infos = par.step({LEARNER: np.array([3.0, 4.0]), "peer_1": np.array([0.375, 0.5])})
    assert infos["peer_0"]["distance"] == 0.625  # the deterministic action was still pending
    assert infos["peer_1"]["distance"] == 0.0
    assert infos["peer_0"]["uniqueness"] == 0.625  # one step counted, not three


def test_set_deterministic_action_checks_its_input(hopper):
    par, clock = hopper
    with pytest.raises(ValueError, match="deterministic action contains NaN or infinite"):
        par.set_deterministic_action(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match=r"deterministic action has shape \(4,\), expected \(3,\)"):
        par.set_deterministic_action(np.zeros(4))
    with pytest.raises(TypeError, match="deterministic action must be numeric"):
        par.set_deterministic_action(["a", "b", "c"])


def test_step_before_reset_and_after_the_end(tiny, const_peer):
    par = parallel_env(tiny(), [const_peer([0.0, 0.0])], constraint=ConstraintSpec(threshold=1.0, rule="average", start_step=0))
    with pytest.raises(RuntimeError, match="call reset\\(\\) before step\\(\\)"):
        par.step({LEARNER: np.zeros(2)})
    with pytest.raises(RuntimeError, match="call reset\\(\\) before state\\(\\)"):
        par.state()
    par.reset(seed=0)
    par.step({LEARNER: np.zeros(2)})  # t = 0
    par.step({LEARNER: np.zeros(2)})  # t = 1 > tS, U = 0 < 1: ends
    assert par.agents == []
    with pytest.raises(RuntimeError, match="the episode is over: call reset\\(\\)"):
        par.step({LEARNER: np.zeros(2)})
    assert par.task.num_steps == 2


def test_unknown_agent_in_spaces(tiny):
    par = parallel_env(tiny(), threshold=0.1)
    with pytest.raises(ValueError, match="unknown agent 'peer_0'"):
        par.observation_space("peer_0")
    with pytest.raises(ValueError, match="unknown agent 'x'"):
        par.action_space("x")


# ---------------------------------------------------------------------- construction
BAD_CONFIGS = [
    (dict(threshold=-0.1), ValueError, "threshold must be a finite number >= 0, got -0.1"),
    (dict(threshold=float("nan")), ValueError, "threshold must be a finite number >= 0"),
    (dict(threshold=float("inf")), ValueError, "threshold must be a finite number >= 0"),
    (dict(threshold=0.5, start_step=-1), ValueError, "start_step must be an integer >= 0, got -1"),
    (dict(threshold=0.5, start_step=2.5), ValueError, "start_step must be an integer >= 0, got 2.5"),
    (dict(threshold=0.5, bound=0.0), ValueError, "bound must be a finite number > 0"),
    (dict(threshold=0.5, bound=-1.0), ValueError, "bound must be a finite number > 0"),
    (dict(threshold=0.5, rule="sometimes"), ValueError, "unknown constraint 'sometimes'"),
    (dict(threshold=0.5, metric="cosine"), ValueError, "unknown metric 'cosine'"),
    (dict(threshold=0.5, vote_rule="most"), ValueError, "unknown vote_rule 'most'"),
    (dict(threshold=0.5, vote_rule=3), ValueError, r"vote_rule=3 needs 1 <= k <= number of peers \(2\)"),
    (dict(threshold=0.5, vote_rule=0), ValueError, r"vote_rule=0 must be at least 1"),
    (dict(threshold=0.5, vote_rule=-1), ValueError, "vote_rule=-1"),
    (dict(threshold=0.5, vote_rule=True), TypeError, "vote_rule must be .* not a bool"),
]


@pytest.mark.parametrize("kwargs, exc, match", BAD_CONFIGS)
def test_bad_configuration_raises_before_the_task_is_built(const_peer, kwargs, exc, match, monkeypatch):
    made = []

    def factory():
        made.append(True)
        raise AssertionError("the task should not have been built")

    def no_make(*args, **kw):
        made.append(args)
        raise AssertionError("gym.make should not have been called")

    monkeypatch.setattr(gym, "make", no_make)
    peers = [const_peer([0.0] * 3), const_peer([1.0] * 3)]

    def settings():  # r0 alone through the shorthand, the rest as the spec: validated there only
        return kwargs if set(kwargs) == {"threshold"} else dict(constraint=ConstraintSpec(**kwargs))

    with pytest.raises(exc, match=match):
        parallel_env(factory, peers, **settings())
    with pytest.raises(exc, match=match):
        parallel_env("Hopper-v5", peers, **settings())
    assert made == []


def test_vote_rule_out_of_range_with_one_peer(const_peer, tiny):
    with pytest.raises(ValueError, match=r"vote_rule=2 needs 1 <= k <= number of peers \(1\)"):
        parallel_env(tiny(), [const_peer([0.0, 0.0])], constraint=ConstraintSpec(threshold=0.5, vote_rule=2))
    par = parallel_env(tiny(), [const_peer([0.0, 0.0])], constraint=ConstraintSpec(threshold=0.5, vote_rule=1))  # in range: fine
    assert par.num_peers == 1


def test_unknown_task():
    with pytest.raises(ValueError, match="cannot make task 'NoSuchTask-v0'"):
        parallel_env("NoSuchTask-v0", threshold=0.5)
    with pytest.raises(ValueError, match="cannot make task 'Hopper-v99'"):
        parallel_env("Hopper-v99", threshold=0.5)
    with pytest.raises(TypeError, match="task must be a Gymnasium id or a zero-argument factory"):
        parallel_env(42, threshold=0.5)
    with pytest.raises(TypeError, match="the task factory returned dict, not a gymnasium.Env"):
        parallel_env(lambda: {}, threshold=0.5)


def test_peers_that_do_not_fit_the_task(make_mlp, task_dims):
    obs_dim, act_dim = task_dims["Hopper-v5"]
    with pytest.raises(ValueError, match="peer_1 expects observations of size 17, the task gives 11"):
        parallel_env("Hopper-v5", [make_mlp(0, obs_dim, act_dim), make_mlp(1, 17, act_dim)], threshold=0.5)
    with pytest.raises(ValueError, match="peer_0 outputs actions of size 6, the task takes 3"):
        parallel_env("Hopper-v5", [make_mlp(0, obs_dim, 6)], threshold=0.5)

    def wrong_width(obs):
        return np.zeros((len(obs), 6))

    def one_row(obs):
        return np.zeros(act_dim)

    def not_finite(obs):
        return np.full((len(obs), act_dim), np.nan)

    def crashes(obs):
        raise KeyError("boom")

    with pytest.raises(ValueError, match=r"peer_0 returned actions of shape \(2, 6\) for 2 observations, expected \(2, 3\)"):
        parallel_env("Hopper-v5", [wrong_width], threshold=0.5)
    with pytest.raises(ValueError, match=r"peer_1 returned actions of shape \(3,\)"):
        parallel_env("Hopper-v5", [make_mlp(0, obs_dim, act_dim), one_row], threshold=0.5)
    with pytest.raises(ValueError, match="peer_0 returned NaN or infinite actions"):
        parallel_env("Hopper-v5", [not_finite], threshold=0.5)
    with pytest.raises(ValueError, match=r"peer_0 failed on observations of shape \(2, 11\): KeyError: 'boom'"):
        parallel_env("Hopper-v5", [crashes], threshold=0.5)
    with pytest.raises(TypeError, match="a peer must be callable"):
        parallel_env("Hopper-v5", ["not a policy"], threshold=0.5)


def test_a_peer_that_goes_wrong_mid_episode(tiny):
    """Shape checks also apply at every step, before the task moves."""

    def flaky(obs):
        return np.zeros((len(obs), 2)) if obs[0, 0] < 2 else np.zeros((len(obs), 5))

    par = parallel_env(tiny(), [flaky], threshold=0.0)
    par.reset(seed=0)
    par.step({LEARNER: np.zeros(2)})
    par.step({LEARNER: np.zeros(2)})
    with pytest.raises(ValueError, match=r"peer_0 returned actions of shape \(1, 5\)"):
        par.step({LEARNER: np.zeros(2)})
    assert par.task.num_steps == 2


def test_a_ctrl_c_inside_a_failed_import_is_a_ctrl_c_not_a_missing_package(monkeypatch):
    """A Ctrl-C while MuJoCo's bindings initialise surfaces as ImportError, then as Gymnasium's
    "MuJoCo is not installed"; make_task gives the interrupt back instead."""
    import gymnasium as gym

    from ipd_zoo.tasks import make_task

    def interrupted_import(*args, **kwargs):
        try:
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as exc:
                raise ImportError("initialization failed") from exc
        except ImportError as exc:
            raise gym.error.DependencyNotInstalled("MuJoCo is not installed") from exc

    monkeypatch.setattr(gym, "make", interrupted_import)
    with pytest.raises(KeyboardInterrupt):
        make_task("Hopper-v5")

    def missing(*args, **kwargs):
        raise gym.error.DependencyNotInstalled("MuJoCo is not installed")

    monkeypatch.setattr(gym, "make", missing)
    with pytest.raises(ValueError, match="MuJoCo is not installed"):
        make_task("Hopper-v5")
