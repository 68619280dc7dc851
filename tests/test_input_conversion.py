"""Issue 19, parts 1-3: inputs are converted or refused before anything steps, and every
refusal names the argument or the peer.

* the learner's action is converted once (a torch tensor included) and the checked array is
  what steps the task; a step refused by the peers or by the task leaves no trace;
* a peer whose action is not finite, or so large that its distance overflows, is named;
* ``learner_policy`` and ``max_cycles`` given wrongly, and a peer returning strings, get a
  one-line message that says what was expected.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from ipd_zoo import LEARNER, ConstraintSpec, SocialInfluenceVectorEnv, learner_env, make_vector_task, parallel_env

torch = pytest.importorskip("torch")

HOPPER = "Hopper-v5"


def _zeros_peer(obs):
    return np.zeros((len(obs), 3))


def _mujoco_clock(par):
    data = par.task.unwrapped.data
    return float(data.time), data.qpos.copy()


# ---------------------------------------------------------------------- 1. conversion before the step
def test_a_torch_tensor_steps_hopper_like_the_same_numpy_array():
    """A CPU tensor is converted once and the converted array steps MuJoCo: the same episode as
    with numpy, and the env's step counter, observation and statistics all move together."""
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(5, 3)).astype(np.float32)
    runs = []
    for convert in (np.asarray, torch.from_numpy):
        par = parallel_env(HOPPER, [_zeros_peer], threshold=0.1, learner_policy="executed")
        par.reset(seed=0)
        trace = [par.step({LEARNER: convert(a)}) for a in actions]
        runs.append((trace, par._t))
        par.close()
    (numpy_trace, numpy_t), (torch_trace, torch_t) = runs
    assert numpy_t == torch_t == 5
    for (o1, r1, _, _, i1), (o2, r2, _, _, i2) in zip(numpy_trace, torch_trace):
        np.testing.assert_array_equal(o1[LEARNER], o2[LEARNER])
        assert r1[LEARNER] == r2[LEARNER]
        assert i1[LEARNER]["uniqueness"] == i2[LEARNER]["uniqueness"]
        assert i1["peer_0"]["distance"] == i2["peer_0"]["distance"]


def test_a_torch_tensor_works_in_the_single_agent_and_vector_views():
    single = learner_env(HOPPER, [_zeros_peer], threshold=0.1, learner_policy="executed")
    single.reset(seed=0)
    _, _, _, _, info = single.step(torch.full((3,), 0.5))
    assert info["peers"]["distance"][0] == pytest.approx(np.sqrt(3 * 0.25))
    single.close()
    vec = SocialInfluenceVectorEnv(
        make_vector_task(HOPPER, 2), [_zeros_peer], threshold=0.1, learner_policy="executed"
    )
    vec.reset(seed=0)
    _, _, _, _, infos = vec.step(torch.full((2, 3), 0.5), deterministic_actions=torch.zeros(2, 3))
    np.testing.assert_array_equal(infos["peer_distance"], np.zeros((2, 1)))
    vec.close()


@pytest.mark.parametrize(
    "action, match",
    [
        (lambda: torch.zeros(3, requires_grad=True), "learner's action cannot be read as a numpy array: .*requires grad"),
        (lambda: [[0.0], [0.0, 0.0], 0.0], "learner's action cannot be read as a numpy array"),
    ],
    ids=["tensor-requiring-grad", "ragged-list"],
)
def test_an_unreadable_action_is_refused_before_the_physics_moves(action, match):
    par = parallel_env(HOPPER, [_zeros_peer], threshold=0.1, learner_policy="executed")
    par.reset(seed=0)
    before = _mujoco_clock(par)
    with pytest.raises(TypeError, match=match):
        par.step({LEARNER: action()})
    after = _mujoco_clock(par)
    assert after[0] == before[0] and np.array_equal(after[1], before[1])
    assert par._t == 0 and par.agents == par.possible_agents
    par.close()


def test_a_step_the_task_refuses_leaves_the_statistics_as_they_were(tiny, const_peer):
    """The constraint counts a step only once the task has taken it: a task that raises (here
    on its second step) leaves the running uniqueness, the pending deterministic action and the
    step counter as they were, so the next good step is the one that would have happened."""
    make = tiny()
    refuse = {"now": False}

    def fragile():
        task = make()
        step = task.step

        def step_or_fail(action):
            if refuse["now"]:
                raise RuntimeError("the task refused this step")
            return step(action)

        task.step = step_or_fail
        return task

    par = parallel_env(fragile, [const_peer([0.0, 0.0])], threshold=0.1)
    par.reset(seed=0)
    par.step({LEARNER: np.zeros(2)}, deterministic_action=[3.0, 4.0])  # d = 5
    par.set_deterministic_action([0.0, 1.0])  # d = 1, pending
    refuse["now"] = True
    with pytest.raises(RuntimeError, match="the task refused this step"):
        par.step({LEARNER: np.zeros(2)})
    refuse["now"] = False
    assert par._t == 1
    _, _, _, _, infos = par.step({LEARNER: np.zeros(2)})
    assert infos["peer_0"]["distance"] == 1.0  # the pending action survived the refused step
    assert infos["peer_0"]["uniqueness"] == 3.0  # (5 + 1) / 2: two steps counted, not three


# ---------------------------------------------------------------------- 2. non-finite distances
def test_a_peer_whose_distance_overflows_is_named_and_nothing_steps():
    def huge(obs):
        return np.full((len(obs), 3), 1e300)  # finite, but its squared distance overflows

    par = parallel_env(HOPPER, [_zeros_peer, huge], threshold=0.1, learner_policy="executed")
    par.reset(seed=0)
    before = _mujoco_clock(par)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy's own overflow warning
        with pytest.raises(ValueError, match=r"peer_1's distance to the learner overflowed to inf"):
            par.step({LEARNER: np.zeros(3)})
    assert _mujoco_clock(par)[0] == before[0] and par._t == 0
    par.close()


@pytest.mark.parametrize("metric", ["l2", "l1"])
def test_the_vector_env_names_a_peer_whose_distance_overflows(metric):
    state = {"calls": 0}

    def goes_huge(obs):
        state["calls"] += 1  # the construction's probe is fine; then finite actions too large to compare
        return np.full((len(obs), 3), 1e308 if state["calls"] > 1 else 0.0)

    vec = SocialInfluenceVectorEnv(
        make_vector_task(HOPPER, 2), [_zeros_peer, goes_huge], constraint=ConstraintSpec(threshold=0.1, metric=metric),
        learner_policy="executed",
    )
    vec.reset(seed=0)
    count = vec.constraint._count.copy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(ValueError, match=r"peer_1's distance to the learner overflowed to inf"):
            vec.step(np.zeros((2, 3)))
    np.testing.assert_array_equal(vec.constraint._count, count)  # nothing was counted
    vec.close()


def test_a_frozen_mlp_answering_nan_is_named(make_mlp):
    """A FrozenMLP fed a NaN observation answers NaN: the env names it instead of going on with U = NaN."""
    peer = make_mlp(0, 11, 3, obs_clip=None)
    par = parallel_env(HOPPER, [peer], threshold=0.1, learner_policy="executed")
    par.reset(seed=0)
    par._obs_row[0, 0] = np.nan  # as if the task had produced it
    with pytest.raises(ValueError, match=r"peer_0 returned NaN or infinite actions"):
        par.step({LEARNER: np.zeros(3)})
    assert par._t == 0
    par.close()


# ---------------------------------------------------------------------- 3. messages
@pytest.mark.parametrize(
    "policy, exc, match",
    [
        (np.zeros(3), TypeError, r"learner_policy must be a callable .*got ndarray; to compare a fixed action"),
        ([0.0, 0.0, 0.0], TypeError, r"learner_policy must be a callable .*got list"),
        ("executd", ValueError, r"learner_policy='executd' is not a policy; the only string it takes is 'executed'"),
        (3, TypeError, r"learner_policy must be a callable .*got int$"),
    ],
)
def test_a_learner_policy_that_is_not_a_policy(policy, exc, match):
    with pytest.raises(exc, match=match):
        parallel_env(HOPPER, [_zeros_peer], threshold=0.1, learner_policy=policy)
    par = parallel_env(HOPPER, [_zeros_peer], threshold=0.1)
    with pytest.raises(exc, match=match):
        par.set_learner_policy(policy)
    par.close()


@pytest.mark.parametrize(
    "returns, match",
    [
        (lambda obs: (np.zeros(3), None), r"learner_policy returned a tuple of 2; pass a function returning only the action, "
         r"e\.g\. lambda obs: model\.predict\(obs, deterministic=True\)\[0\]"),
        (lambda obs: None, "learner_policy returned None; it must return the deterministic action"),
    ],
    ids=["sb3-predict-tuple", "none"],
)
def test_a_learner_policy_returning_more_than_the_action(returns, match):
    par = parallel_env(HOPPER, [_zeros_peer], threshold=0.1, learner_policy=returns)
    par.reset(seed=0)
    before = _mujoco_clock(par)
    with pytest.raises(TypeError, match=match):
        par.step({LEARNER: np.zeros(3)})
    assert _mujoco_clock(par)[0] == before[0]
    par.close()


def test_a_learner_policy_returning_a_tuple_of_numbers_is_an_action():
    par = parallel_env(HOPPER, [_zeros_peer], threshold=0.1, learner_policy=lambda obs: (0.0, 0.0, 1.0))
    par.reset(seed=0)
    _, _, _, _, infos = par.step({LEARNER: np.zeros(3)})
    assert infos["peer_0"]["distance"] == 1.0
    par.close()


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "10", 0, 2.5, True])
def test_max_cycles_that_is_not_a_positive_integer(bad):
    with pytest.raises(ValueError, match=r"max_cycles must be a positive integer or None, got "):
        parallel_env(HOPPER, max_cycles=bad)


def test_a_peer_returning_strings_is_named():
    state = {"calls": 0}

    def words(obs):
        state["calls"] += 1  # numbers for the construction's probe and reset, then words
        return np.zeros((len(obs), 3)) if state["calls"] <= 2 else np.full((len(obs), 3), "left")

    par = parallel_env(HOPPER, [_zeros_peer, words], threshold=0.1, learner_policy="executed")
    par.reset(seed=0)
    before = _mujoco_clock(par)
    with pytest.raises(ValueError, match=r"^peer_1 returned actions that are not an array of numbers .*"
                       r"a peer must return a \(B, act_dim\) array of floats$"):
        par.step({LEARNER: np.zeros(3)})
    assert _mujoco_clock(par)[0] == before[0]
    par.close()
