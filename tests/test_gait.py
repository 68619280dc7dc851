"""Gait descriptors: a hand-made trace, and scripted Hopper episodes whose foot contacts are known."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from agents.evaluation.gait import GaitTrace, descriptor_names, descriptors, feet_of, gait_descriptors

GRAVITY = 9.81


def _trace(contacts, dt=0.01, height=1.0, pitch=0.0, vx=0.0):
    t = GaitTrace(("a", "b"), dt)
    for c in contacts:
        t.contacts.append(np.asarray(c, dtype=bool))
        t.height.append(height)
        t.pitch.append(pitch)
        t.x_velocity.append(vx)
    return t


def test_a_periodic_foot_gives_its_frequency_and_contact_share():
    # Foot a: down 2 steps, up 3 steps, period 5 steps of 0.01 s -> 20 Hz, down 40 % of steps.
    pattern = [(1, 0), (1, 0), (0, 0), (0, 0), (0, 1)] * 20
    got = descriptors([_trace(pattern, height=1.2, pitch=-0.1, vx=2.0)])
    assert got["contact_a"] == pytest.approx(0.4)
    assert got["contact_b"] == pytest.approx(0.2)
    assert got["stride_frequency"] == pytest.approx(20.0)
    assert (got["torso_height"], got["torso_pitch"], got["forward_velocity"]) == pytest.approx((1.2, -0.1, 2.0))


def test_a_foot_that_never_changes_has_no_stride_and_short_episodes_none():
    assert descriptors([_trace([(1, 1)] * 40)])["stride_frequency"] == 0.0
    assert math.isnan(descriptors([_trace([(1, 0), (0, 0)] * 5)])["stride_frequency"])


def _hopper_with_zero_action(lift: float, steps: int) -> GaitTrace:
    env = gym.make("Hopper-v5")
    try:
        env.reset(seed=0)
        sim = env.unwrapped
        qpos, qvel = sim.data.qpos.copy(), sim.data.qvel.copy()
        qpos[1] += lift
        sim.set_state(qpos, qvel)
        trace = GaitTrace(feet_of("Hopper-v5"), float(sim.dt))
        for _ in range(steps):
            env.step(np.zeros(3))
            trace.record(sim.model, sim.data)
    finally:
        env.close()
    return trace


def test_a_dropped_hopper_touches_the_floor_when_free_fall_says():
    # Lifted 1 m, motors off: the foot is in the air for sqrt(2 h / g) = 0.45 s, 56 steps of
    # 8 ms, then lands and stays down (it cannot push off with zero torque).
    trace = _hopper_with_zero_action(1.0, 100)
    foot = np.array(trace.contacts)[:, 0]
    first = int(np.argmax(foot))
    fall_steps = math.sqrt(2 * 1.0 / GRAVITY) / trace.dt
    assert not foot[: int(fall_steps)].any()
    assert fall_steps <= first <= fall_steps + 6  # the foot starts a few cm above the floor
    assert foot[first:].all()
    assert descriptors([trace])["contact_foot_geom"] == pytest.approx((100 - first) / 100)
    assert descriptors([trace])["torso_height"] > 1.25  # it started 1 m above its standing height


def test_gait_descriptors_of_a_policy_on_hopper():
    got = gait_descriptors(lambda obs: np.zeros((1, 3)), "Hopper-v5", episodes=1, seed=0)
    assert set(got) == set(descriptor_names("Hopper-v5"))
    assert 0.5 < got["contact_foot_geom"] <= 1.0  # it stands on its foot until it topples
    with pytest.raises(ValueError, match="foot geoms are known for"):
        feet_of("Ant-v5")


def test_gait_distance_standardises_each_descriptor_by_the_members_spread():
    from agents.evaluation.gait_distance import gait_distance_matrix

    members = [
        {"torso_height": 1.2, "stride_frequency": 1.5, "contact_foot_geom": 0.3},
        {"torso_height": 1.3, "stride_frequency": 1.5, "contact_foot_geom": None},
        {"torso_height": 1.5, "stride_frequency": 2.0, "contact_foot_geom": 0.4},
    ]
    got = gait_distance_matrix(members)
    assert got is not None
    assert got.names == ("torso_height", "stride_frequency") and got.left_out == ("contact_foot_geom",)
    h = np.array([1.2, 1.3, 1.5]) / np.std([1.2, 1.3, 1.5])
    f = np.array([1.5, 1.5, 2.0]) / np.std([1.5, 1.5, 2.0])
    expected = np.sqrt((h[:, None] - h[None]) ** 2 + (f[:, None] - f[None]) ** 2)
    assert np.allclose(got.distances, expected, rtol=0, atol=1e-12)
    assert np.array_equal(got.distances, got.distances.T) and np.all(np.diag(got.distances) == 0)
    # Scale-free: metres or centimetres give the same distances.
    scaled = [{k: (v * 100 if k == "torso_height" and v is not None else v) for k, v in m.items()} for m in members]
    assert np.allclose(gait_distance_matrix(scaled).distances, got.distances, rtol=1e-12)


def test_gait_distance_needs_every_member_measured():
    from agents.evaluation.gait_distance import gait_distance_matrix

    assert gait_distance_matrix([{"torso_height": 1.0}, None]) is None
    assert gait_distance_matrix([{"torso_height": 1.0}]) is None
    assert gait_distance_matrix([{"torso_height": 1.0}, {"torso_height": 1.0}]) is None  # nothing varies


def test_a_descriptor_that_varies_by_round_off_only_is_left_out():
    from agents.evaluation.gait_distance import gait_distance_matrix

    # 0.1 + 0.2 and 0.3 differ in the last bit: their std is ~1e-17, which must not count as a spread.
    members = [{"torso_pitch": 0.1 + 0.2, "torso_height": 1.0}, {"torso_pitch": 0.3, "torso_height": 1.2},
               {"torso_pitch": 0.3, "torso_height": 1.3}]
    got = gait_distance_matrix(members)
    assert got.names == ("torso_height",) and got.left_out == ("torso_pitch",)
