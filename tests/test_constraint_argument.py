"""Every view takes the constraint one way: ``constraint=ConstraintSpec(...)``, or ``threshold=``
alone as its shorthand. A setting given on its own is refused with the spec to write instead,
and one rule (:class:`~ipd_zoo.envs.learner_action.LearnerActionSource`) decides which of the
learner's actions is compared, the same in the single and the batched views."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import ipd_zoo
from ipd_zoo import LEARNER, ConstraintSpec, SocialInfluenceVectorEnv, env, learner_env, make_vector_task, parallel_env


def _views(tiny, const_peer):
    """Each view's constructor as ``build(**constraint_kwargs)``."""
    peers = [const_peer([0.0, 0.0])]
    return {
        "parallel_env": lambda **kw: parallel_env(tiny(), peers, **kw),
        "env (AEC)": lambda **kw: env(tiny(), peers, **kw),
        "learner-only parallel_env": lambda **kw: parallel_env(tiny(), peers, peers_as_agents=False, **kw),
        "learner_env": lambda **kw: learner_env(tiny(), peers, **kw),
        "gymnasium.make": lambda **kw: gym.make("ipd_zoo/Hopper-v5", peers=[const_peer([0.0] * 3)], **kw),
        "SocialInfluenceVectorEnv": lambda **kw: SocialInfluenceVectorEnv(make_vector_task(tiny(), 2), peers, **kw),
    }


VIEWS = ["parallel_env", "env (AEC)", "learner-only parallel_env", "learner_env", "gymnasium.make", "SocialInfluenceVectorEnv"]


@pytest.mark.parametrize("view", VIEWS)
def test_a_loose_setting_is_refused_with_the_spec_to_write(tiny, const_peer, view):
    build = _views(tiny, const_peer)[view]
    with pytest.raises(TypeError) as caught:
        build(threshold=0.5, start_step=20)
    # (gymnasium.make adds the kwargs it was given after the message)
    assert str(caught.value).startswith(
        "start_step= is a ConstraintSpec field: pass constraint=ConstraintSpec(threshold=0.5, start_step=20)"
    )
    with pytest.raises(TypeError, match=r"^metric=, enforce= are ConstraintSpec fields: pass "
                       r"constraint=ConstraintSpec\(threshold=\.\.\., metric='l1', enforce=False\)"):
        build(metric="l1", enforce=False)


@pytest.mark.parametrize("view", VIEWS)
def test_a_rule_name_is_not_a_constraint(tiny, const_peer, view):
    build = _views(tiny, const_peer)[view]
    with pytest.raises(TypeError, match=r"constraint='average': constraint= takes a ConstraintSpec, not a rule "
                       r"name; pass constraint=ConstraintSpec\(threshold=0\.5, rule='average'\)"):
        build(threshold=0.5, constraint="average")


@pytest.mark.parametrize("view", VIEWS)
def test_r0_is_given_once(tiny, const_peer, view):
    build = _views(tiny, const_peer)[view]
    with pytest.raises(TypeError, match=r"threshold=0\.5 and constraint= both give r0"):
        build(threshold=0.5, constraint=ConstraintSpec(threshold=0.5))


@pytest.mark.parametrize("view", VIEWS)
def test_the_shorthand_and_the_spec_give_the_same_constraint(tiny, const_peer, view):
    build = _views(tiny, const_peer)[view]
    short, full = build(threshold=0.5), build(constraint=ConstraintSpec(threshold=0.5))
    assert _spec(short) == _spec(full) == ConstraintSpec(threshold=0.5)
    with pytest.raises(ValueError, match=r"threshold must be a finite number >= 0, got -1"):  # the spec's check
        build(threshold=-1)


def _spec(view) -> ConstraintSpec:
    """The spec a view runs with, whichever view it is."""
    inner = view.unwrapped
    if isinstance(inner, ipd_zoo.LearnerEnv):
        return inner.social_env.spec
    if isinstance(inner, SocialInfluenceVectorEnv):
        return inner.constraint_spec
    return getattr(inner, "parallel", inner).spec


def test_a_vector_env_names_an_unknown_keyword(tiny, const_peer):
    with pytest.raises(TypeError, match=r"^SocialInfluenceVectorEnv\(\) got an unexpected keyword argument 'colour'$"):
        SocialInfluenceVectorEnv(make_vector_task(tiny(), 2), [const_peer([0.0, 0.0])], threshold=0.5, colour=1)


def test_which_action_is_compared_is_the_same_rule_in_every_view(tiny, const_peer):
    """Peer at [0, 0]: the distance is the norm of the compared action. Given with the step beats
    one set before it, which beats the policy, which beats the executed action."""
    policy = [1.0, 0.0]
    par = parallel_env(tiny(), [const_peer([0.0, 0.0])], threshold=0.0, learner_policy=lambda obs: np.array(policy))
    vec = SocialInfluenceVectorEnv(make_vector_task(tiny(), 1), [const_peer([0.0, 0.0])], threshold=0.0,
                                   learner_policy=lambda obs: np.array([policy]))
    par.reset(seed=0)
    vec.reset(seed=0)
    executed = np.array([4.0, 0.0])

    def both(given=None, pending=None):
        if pending is not None:
            par.set_deterministic_action(np.array(pending))
            vec.set_deterministic_actions(np.array([pending]))
        single = par.step({LEARNER: executed}, deterministic_action=None if given is None else np.array(given))
        batched = vec.step(executed[None], None if given is None else np.array([given]))
        return single[4]["peer_0"]["distance"], batched[4]["peer_distance"][0, 0]

    assert both(given=[3.0, 0.0], pending=[2.0, 0.0]) == (3.0, 3.0)
    assert both(pending=[2.0, 0.0]) == (2.0, 2.0)
    assert both() == (1.0, 1.0)  # the pending action was used once
    par.set_learner_policy(None)
    vec.set_learner_policy(None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert both() == (4.0, 4.0)
    assert sum("executed (noisy) action" in str(w.message) for w in caught) == 2
