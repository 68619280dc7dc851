"""The method registry: each method's peers, constraint, reward streams and PPO settings, declared once."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents import METHODS, PPOConfig, get_method
from agents.learn.gradient_steps import LossSettings, bisector_gradient, ppo_gradient
from agents.methods import PAPER_METHODS, Method, MethodHooks, ShapingSettings, StepSignals, novelty
from agents.learn.actor_critic import ActorCritic
from helpers import small_population_config

REWARD = np.array([1.0, -2.0, 0.5])
UNIQUENESS = np.array([0.9, np.inf, 0.2])  # the second episode has no peer to be unique against
SHAPING = ShapingSettings(weight=0.5, novelty_offset=0.6)


@pytest.mark.parametrize("name", sorted(METHODS))
def test_every_method_gives_one_stream_per_value_head(name):
    method = get_method(name)
    streams = method.reward_streams(SHAPING)(REWARD, UNIQUENESS)
    assert len(streams) == method.num_values
    assert all(s.shape == REWARD.shape and np.isfinite(s).all() for s in streams)


def test_the_table_of_methods():
    got = {m.name: (m.role, m.has_peers, m.enforce, m.num_values, m.gradient_step) for m in METHODS.values()}
    assert got == {
        "ppo": ("baseline", False, False, 1, ppo_gradient),
        "ipd": ("constraint", True, True, 1, ppo_gradient),
        "wsr": ("shaping", True, False, 1, ppo_gradient),
        "tnb": ("gradient", True, False, 2, bisector_gradient),
        "lagrangian": ("multiplier", True, False, 1, ppo_gradient),
    }
    assert PAPER_METHODS == ("ppo", "ipd", "wsr", "tnb")


def test_ppo_and_ipd_learn_from_the_task_reward_alone():
    for name in ("ppo", "ipd"):
        (stream,) = get_method(name).reward_streams(SHAPING)(REWARD, UNIQUENESS)
        np.testing.assert_array_equal(stream, REWARD)


def test_wsr_adds_the_weighted_novelty_where_uniqueness_is_measured():
    (stream,) = get_method("wsr").reward_streams(SHAPING)(REWARD, UNIQUENESS)
    np.testing.assert_allclose(stream, [1.0 + 0.5 * 0.3, -2.0, 0.5 + 0.5 * (0.2 - 0.6)])
    (unshaped,) = get_method("wsr").reward_streams(ShapingSettings(weight=0.0))(REWARD, UNIQUENESS)
    np.testing.assert_array_equal(unshaped, REWARD)


def test_tnb_learns_the_task_reward_and_the_novelty_apart():
    task, nov = get_method("tnb").reward_streams(SHAPING)(REWARD, UNIQUENESS)
    np.testing.assert_array_equal(task, REWARD)
    np.testing.assert_allclose(nov, [0.3, 0.0, -0.4])
    np.testing.assert_array_equal(novelty(np.array([np.nan, 1.0]), 0.25), [0.0, 0.75])


def test_unknown_method_names_the_known_ones():
    with pytest.raises(ValueError, match="unknown method 'dqn'; expected one of ppo, ipd, wsr, tnb"):
        get_method("dqn")


@pytest.mark.parametrize("name, enforce", [("ppo", False), ("ipd", True), ("wsr", False), ("tnb", False)])
def test_the_method_not_the_user_decides_enforce(tmp_path, name, enforce):
    config = small_population_config(tmp_path, method=name, vote_rule="majority", metric="l1", bound=0.3)
    spec = config.constraint_spec(threshold=0.7)
    assert (spec.enforce, spec.threshold, spec.vote_rule, spec.metric, spec.bound) == (enforce, 0.7, "majority", "l1", 0.3)


def test_novelty_offset_is_zero_as_in_the_official_runs_or_r0_on_request(tmp_path):
    from agents.training.config import parse_offset

    assert small_population_config(tmp_path).shaping(0.7) == ShapingSettings(weight=0.5, novelty_offset=0.0)
    assert small_population_config(tmp_path, novelty_offset="r0").shaping(0.7) == ShapingSettings(0.5, 0.7)
    assert small_population_config(tmp_path, novelty_offset=0.2, weight=2.0).shaping(0.7) == ShapingSettings(2.0, 0.2)
    assert parse_offset("r0") == "r0" and parse_offset("0.25") == 0.25
    with pytest.raises(ValueError, match="a number or 'r0'"):
        parse_offset("zero")


def test_tnb_step_on_hand_computed_gradients():
    """|g_f| = 3, |g_g| = 4: the stride is (3 + 4) / 2 = 3.5, along the bisector (cos > 0) or along
    the task gradient with its component against the novelty gradient removed (cos <= 0)."""
    from agents.learn.gradient_steps import tnb_step

    close = np.testing.assert_allclose
    f = np.array([3.0, 0.0])
    # orthogonal (cos = 0): the task gradient's direction
    close(tnb_step(f, np.array([0.0, 4.0])), [3.5, 0.0])
    # 60 degrees apart: f + 3/4 g = [4.5, 1.5 sqrt 3] points at 30 degrees, the bisector
    close(tnb_step(f, np.array([2.0, 2.0 * 3**0.5])), 3.5 * np.array([3**0.5 / 2, 0.5]))
    # opposed: the projection leaves nothing to follow
    close(tnb_step(f, np.array([-4.0, 0.0])), [0.0, 0.0], atol=1e-12)
    # 135 degrees, |f| = 3 sqrt 2: f + 3/4 g = [0, 3], stride (3 sqrt 2 + 4) / 2
    close(tnb_step(np.array([3.0, 3.0]), np.array([-4.0, 0.0])), [0.0, (3 * 2**0.5 + 4) / 2], atol=1e-12)
    # no novelty gradient: the task's, unscaled
    close(tnb_step(f, np.zeros(2)), f)


def test_bisector_gradient_moves_every_parameter_by_the_tnb_step():
    """The TNB step over all parameters, against torch autograd of the two PPO losses."""
    from agents.learn.gradient_steps import tnb_step
    from agents.learn.ppo_loss import ppo_loss
    from torch_reference import reference_ppo_loss, value_losses

    torch.manual_seed(0)
    agent = ActorCritic(4, 2, PPOConfig(actor_hidden=(8,), critic_hidden=(8,)), num_values=2)
    rng = np.random.default_rng(0)
    b = 16
    obs = rng.normal(size=(b, 4)).astype(np.float32)
    forward = agent.forward_pass(obs)
    actions = (forward.mean + rng.normal(size=(b, 2))).astype(np.float32)
    old_logp = rng.normal(size=b).astype(np.float32)
    adv, ret = rng.normal(size=(b, 2)).astype(np.float32), rng.normal(size=(b, 2)).astype(np.float32)
    old_value = forward.value + np.float32(0.1)
    settings = LossSettings(clip=0.2, ent_coef=0.01, vf_coef=0.5, clip_vloss=True)
    loss = ppo_loss(forward.mean, agent.log_std_np, forward.value, actions, old_logp, adv, ret, old_value,
                    settings.clip, settings.clip_vloss)
    bisector_gradient(agent, forward, loss, settings)
    got = agent.grads.copy()

    t = torch.from_numpy
    params = list(agent.parameters())
    mean, value = agent.actor(t(obs)), agent.critic(t(obs))
    _, pg, _, entropy, _ = reference_ppo_loss(mean, agent.log_std, value, t(actions), t(old_logp), t(adv), t(ret),
                                              t(old_value), *settings)
    v_task, v_nov = value_losses(value, t(ret), t(old_value), 0.2, True)
    flat = lambda loss: torch.cat([  # noqa: E731
        (torch.zeros_like(p) if g is None else g).reshape(-1)
        for g, p in zip(torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True), params)
    ]).numpy()
    g_task = flat(pg[0] - 0.01 * entropy + 0.5 * v_task)
    g_nov = flat(pg[1] + 0.5 * v_nov)
    np.testing.assert_allclose(got, tnb_step(g_task, g_nov), rtol=1e-4, atol=1e-6)
    assert np.linalg.norm(got) == pytest.approx((np.linalg.norm(g_task) + np.linalg.norm(g_nov)) / 2, rel=1e-4)


def test_a_saved_null_offset_still_means_r0_and_none_is_refused(tmp_path):
    from agents.training import PopulationConfig

    assert PopulationConfig.from_saved({"novelty_offset": None})["novelty_offset"] == "r0"
    assert PopulationConfig.from_saved({})["novelty_offset"] == "r0"
    with pytest.raises(ValueError, match="--novelty-offset must be a finite number or 'r0', got None"):
        small_population_config(tmp_path, novelty_offset=None).validate()


def test_ppo_hands_the_hooks_step_signals_and_keeps_their_state(tmp_path):
    """PPO reads no method's info keys: the hooks get StepSignals, their end-of-iteration metrics
    join the iteration's, and their state travels in PPO's state_dict."""
    from agents import PPO, PPOConfig
    from ipd_zoo import SocialInfluenceVectorEnv, make_vector_task

    class Counting(MethodHooks):
        def __init__(self):
            super().__init__()
            self.steps, self.iterations = 0, 0

        def streams(self, step):
            assert isinstance(step, StepSignals) and step.uniqueness.shape == step.reward.shape
            self.steps += 1
            return [step.reward]

        def end_iteration(self):
            self.iterations += 1
            return {"counted_steps": float(self.steps)}

        def state_dict(self):
            return {"iterations": self.iterations}

        def load_state_dict(self, state):
            self.iterations = state["iterations"]

    envs = SocialInfluenceVectorEnv(make_vector_task("Hopper-v5", 2), [])
    cfg = PPOConfig(num_envs=2, num_steps=16, num_minibatches=2, update_epochs=1)
    ppo = PPO(envs, cfg, total_timesteps=64, hooks=Counting())
    metrics = ppo.train_iteration()
    assert metrics["counted_steps"] == 16.0 and ppo.state_dict()["method"] == {"iterations": 1}
    other = PPO(envs, cfg, total_timesteps=64, hooks=Counting())
    other.load_state_dict(ppo.state_dict())
    assert other.hooks.iterations == 1
    envs.close()


def test_a_method_entry_names_a_known_role():
    with pytest.raises(ValueError, match="role must be one of baseline, constraint"):
        Method(name="x", summary="", role="novel", has_peers=True, enforce=False, hooks=lambda c: MethodHooks())
