"""Hand-computed traces of every termination rule and vote rule through the ParallelEnv.

The task is ``TinyTask`` (``s_t = [t, z]``, never terminates by itself). Peers are plain
callables with known actions; the learner's action is scripted, so every distance is known:
with a peer answering ``[p, 0]`` and the learner playing ``[x_t, 0]``, ``d_t = |x_t - p|``.

Semantics under test (docs/mechanics.md): ``t`` counts from 0 at the first
step; ``d_j,t`` is measured on ``s_t`` (the observation the action answers); ``u_j,t`` is the
mean of ``d_j,0..t``; ``U_t = min_j u_j,t``;

* cumulative: ``S_t = sum_{k=tS..t} (U_k - r0)``, fire when ``S_t <= -b`` (votes use ``u_j``);
* average: fire when ``t > tS`` and ``U_t < r0`` (votes: ``u_j,t < r0``);
* instant: fire when ``t > tS`` and ``min_j d_j,t < r0`` (votes: ``d_j,t < r0``);
* vote rules: ``any`` ends on ``U``; ``majority``: more than half vote; ``all``; int ``k``: >= k.

Each scenario states the expected values literally (worked out in the comments); a small
pure-Python re-derivation (:func:`by_hand`) additionally checks every info value at every step.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from ipd_zoo import LEARNER, ConstraintSpec, parallel_env


# ---------------------------------------------------------------------- helpers
def run(tiny, const_peer, peer_positions, xs, horizon=None, metric="l2", **settings):
    """Play ``[x_t, 0]`` against peers at ``[p_j, 0]``; return the per-step outputs until the end.
    ``settings`` are the :class:`ConstraintSpec`'s."""
    peers = [const_peer([p, 0.0]) for p in peer_positions]
    par = parallel_env(tiny(), peers, constraint=ConstraintSpec(metric=metric, **settings))
    par.reset(seed=0)
    steps = []
    horizon = len(xs) if horizon is None else horizon
    for t in range(horizon):
        x = xs[min(t, len(xs) - 1)]  # the last scripted action repeats
        out = par.step({LEARNER: np.array([x, 0.0])})
        steps.append(out)
        if not par.agents:
            break
    return par, steps


def by_hand(dist_rows, r0, tS, rule, b=0.1, vote_rule="any"):
    """Explicit re-derivation of the rules: per step ``(u list, U, votes list, terminated)``."""
    m = len(dist_rows[0])
    sums = [0.0] * m
    s_peer = [0.0] * m
    s_u = 0.0
    out = []
    for t, d in enumerate(dist_rows):
        u = []
        for j in range(m):
            sums[j] = sums[j] + d[j]
            u.append(sums[j] / (t + 1))
        big_u = min(u)
        if rule == "cumulative":
            if t >= tS:
                for j in range(m):
                    s_peer[j] = s_peer[j] + (u[j] - r0)
                s_u = s_u + (big_u - r0)
            votes = [s_peer[j] <= -b for j in range(m)]
            fired = s_u <= -b
        elif rule == "average":
            votes = [t > tS and u[j] < r0 for j in range(m)]
            fired = t > tS and big_u < r0
        else:  # instant
            votes = [t > tS and d[j] < r0 for j in range(m)]
            fired = t > tS and min(d) < r0
        n = sum(votes)
        if vote_rule == "any":
            terminated = fired
        elif vote_rule == "majority":
            terminated = 2 * n > m
        elif vote_rule == "all":
            terminated = n == m
        else:
            terminated = n >= vote_rule
        out.append((u, big_u, votes, terminated))
        if terminated:
            break
    return out


def check_steps(steps, dist_rows, expected):
    """Compare every info value of ``steps`` with the hand-derived ``expected`` (see by_hand)."""
    assert len(steps) == len(expected), f"ended after {len(steps)} steps, expected {len(expected)}"
    m = len(dist_rows[0])
    for t, ((obs, rewards, terms, truncs, infos), (u, big_u, votes, terminated)) in enumerate(zip(steps, expected)):
        learner = infos[LEARNER]
        assert learner["uniqueness"] == pytest.approx(big_u, rel=1e-12, abs=1e-12), f"U at t={t}"
        assert learner["constraint_terminated"] is terminated, f"constraint_terminated at t={t}"
        assert learner["task_terminated"] is False
        assert all(v is terminated for v in terms.values()), f"terminations at t={t}"
        assert not any(truncs.values())
        for j in range(m):
            info = infos[f"peer_{j}"]
            assert info["distance"] == pytest.approx(dist_rows[t][j], rel=1e-12, abs=1e-12), f"d_{j} at t={t}"
            assert info["uniqueness"] == pytest.approx(u[j], rel=1e-12, abs=1e-12), f"u_{j} at t={t}"
            assert info["vote"] is votes[j], f"vote_{j} at t={t}"


def distances_1d(xs, positions, n):
    return [[abs(xs[min(t, len(xs) - 1)] - p) for p in positions] for t in range(n)]


# ---------------------------------------------------------------------- cumulative
def test_cumulative_fires_at_tS_plus_one_on_equality(tiny, const_peer):
    """d = 0.75 every step, r0 = 1, b = 0.5, tS = 3.

    U_t = 0.75, so the margin is -0.25 from t = tS = 3 on: S_3 = -0.25, S_4 = -0.5 <= -0.5.
    The episode ends at t = 4 (the 5th step); counting t from 1, or summing from t = 0, would
    end it earlier. Equality with -b fires (<=)."""
    par, steps = run(tiny, const_peer, [0.0], [0.75], horizon=20, threshold=1.0, start_step=3, bound=0.5)
    assert len(steps) == 5
    dist = [[0.75]] * 5
    expected = [([0.75], 0.75, [False], False)] * 4 + [([0.75], 0.75, [True], True)]
    assert by_hand(dist, 1.0, 3, "cumulative", b=0.5) == expected
    check_steps(steps, dist, expected)
    assert par.agents == []


def test_cumulative_margin_can_recover(tiny, const_peer):
    """A learner that starts as a copy and then moves away: S_t dips, then recovers.

    peer at 0; x = 0, 0, 0, 0, then 2.0 for ever; r0 = 0.5, tS = 2, b = 0.6.
    u_t = 0, 0, 0, 0, 2/5 = 0.4, 4/6, 6/7, ...;  margins from t = 2: -0.5, -0.5 (S_3 = -1.0 ...)
    so it ends at t = 3. With b = 1.2 instead: S_3 = -1.0, S_4 = -1.1, S_5 = -1.1 + 1/6 = -0.933,
    then S keeps rising: it never ends."""
    _, steps = run(tiny, const_peer, [0.0], [0.0] * 4 + [2.0], horizon=30, threshold=0.5, start_step=2, bound=0.6)
    assert len(steps) == 4
    dist = distances_1d([0.0] * 4 + [2.0], [0.0], 4)
    check_steps(steps, dist, by_hand(dist, 0.5, 2, "cumulative", b=0.6))

    _, steps = run(tiny, const_peer, [0.0], [0.0] * 4 + [2.0], horizon=30, threshold=0.5, start_step=2, bound=1.2)
    assert len(steps) == 30 and not any(s[2][LEARNER] for s in steps)
    dist = distances_1d([0.0] * 4 + [2.0], [0.0], 30)
    expected = by_hand(dist, 0.5, 2, "cumulative", b=1.2)
    check_steps(steps, dist, expected)
    assert [round(e[1], 6) for e in expected[3:6]] == [0.0, 0.4, round(4 / 6, 6)]


# ---------------------------------------------------------------------- average
def test_average_fires_when_running_mean_drops_below_r0(tiny, const_peer):
    """Peers at 0 and 3; x = 1.5 for t < 4, then 0; r0 = 1.0, tS = 2.

    d_0 = 1.5, 1.5, 1.5, 1.5, 0, 0, 0 -> u_0 = 1.5 (t<=3), 6/5 = 1.2, 6/6 = 1.0, 6/7
    d_1 = 1.5, 1.5, 1.5, 1.5, 3, 3, 3 -> u_1 = 1.5 (t<=3), 9/5, 12/6, 15/7
    U_5 = 1.0 is not < r0 (strict); U_6 = 6/7 < 1 -> ends at t = 6, peer_0 votes, peer_1 not."""
    xs = [1.5] * 4 + [0.0]
    _, steps = run(tiny, const_peer, [0.0, 3.0], xs, horizon=20, threshold=1.0, start_step=2, rule="average")
    assert len(steps) == 7
    dist = distances_1d(xs, [0.0, 3.0], 7)
    expected = by_hand(dist, 1.0, 2, "average")
    assert [e[0] for e in expected] == [
        [1.5, 1.5], [1.5, 1.5], [1.5, 1.5], [1.5, 1.5], [6 / 5, 9 / 5], [1.0, 2.0], [6 / 7, 15 / 7]
    ]
    assert [e[2] for e in expected] == [[False, False]] * 6 + [[True, False]]
    check_steps(steps, dist, expected)


def test_average_waits_until_t_greater_than_tS(tiny, const_peer):
    """d = 0.25 < r0 = 0.5 from the start, tS = 3: the first step that may end is t = 4."""
    _, steps = run(tiny, const_peer, [0.0], [0.25], horizon=20, threshold=0.5, start_step=3, rule="average")
    assert len(steps) == 5
    dist = [[0.25]] * 5
    check_steps(steps, dist, [([0.25], 0.25, [False], False)] * 4 + [([0.25], 0.25, [True], True)])


# ---------------------------------------------------------------------- instant
def test_instant_uses_the_current_distance(tiny, const_peer):
    """Peers at 0 and 1; r0 = 0.3, tS = 2; x = 2, 0.9, 0.05, 2, 2, 1.125.

    d_0 = 2, 0.9, 0.05, 2, 2, 1.125;  d_1 = 1, 0.1, 0.95, 1, 1, 0.125.
    t = 1 (d_1 = 0.1) is before tS and t = 2 (d_0 = 0.05) is tS itself (needs t > tS); t = 3, 4
    are far; t = 5: d_1 = 0.125 < 0.3 -> ends, only peer_1 votes. The running means stay > r0
    at t = 5 (u_0 = 8.075/6, u_1 = 4.175/6), so this is the instant rule, not the average one."""
    xs = [2.0, 0.9, 0.05, 2.0, 2.0, 1.125]
    _, steps = run(tiny, const_peer, [0.0, 1.0], xs, horizon=20, threshold=0.3, start_step=2, rule="instant")
    assert len(steps) == 6
    dist = distances_1d(xs, [0.0, 1.0], 6)
    expected = by_hand(dist, 0.3, 2, "instant")
    assert [e[2] for e in expected] == [[False, False]] * 5 + [[False, True]]
    assert expected[-1][1] == pytest.approx(4.175 / 6)
    check_steps(steps, dist, expected)


def test_instant_is_strict(tiny, const_peer):
    """d = r0 exactly does not fire: peer at 0, x = 0.5, 0.5, 0.5, 0.25; r0 = 0.5, tS = 0 -> t = 3."""
    xs = [0.5, 0.5, 0.5, 0.25]
    _, steps = run(tiny, const_peer, [0.0], xs, horizon=10, threshold=0.5, start_step=0, rule="instant")
    assert len(steps) == 4
    dist = distances_1d(xs, [0.0], 4)
    check_steps(steps, dist, [([0.5], 0.5, [False], False)] * 3 + [([1.75 / 4], 1.75 / 4, [True], True)])


def test_distance_is_measured_on_the_observation_before_the_step(tiny, obs_peer):
    """peer answers [0.25 * s_t[0], 0] = [0.25 t, 0]; learner plays [1, 0] -> d_t = |1 - 0.25 t|.

    On s_t: d = 1, 0.75, 0.5, 0.25 -> with instant, r0 = 0.3, tS = 1 it ends at t = 3.
    (Measured on s_{t+1} it would read 0.75, 0.5, 0.25 and end at t = 2.)"""
    par = parallel_env(tiny(), [obs_peer(0.25)], constraint=ConstraintSpec(threshold=0.3, rule="instant", start_step=1))
    obs, _ = par.reset(seed=1)
    assert obs[LEARNER][0] == 0.0
    seen = []
    for t in range(10):
        obs_before = obs[LEARNER]
        obs, rewards, terms, truncs, infos = par.step({LEARNER: np.array([1.0, 0.0])})
        assert obs[LEARNER][0] == obs_before[0] + 1  # the task moved after the peers looked
        seen.append(infos["peer_0"]["distance"])
        if not par.agents:
            break
    assert seen == [1.0, 0.75, 0.5, 0.25]
    assert infos[LEARNER]["constraint_terminated"] and infos["peer_0"]["vote"]
    assert infos[LEARNER]["uniqueness"] == pytest.approx((1.0 + 0.75 + 0.5 + 0.25) / 4)


# ---------------------------------------------------------------------- vote rules
# instant, tS = 0, r0 = 1.1, peers at 0, 1, 2; x = 1, -0.25, 0.5, 1 (then 1 repeats):
#   t=0: d = [1, 0, 1]          (all < r0, but t = 0 is not > tS) -> votes F F F
#   t=1: d = [0.25, 1.25, 2.25] -> votes T F F (1 vote)
#   t=2: d = [0.5, 0.5, 1.5]    -> votes T T F (2 votes)
#   t=3: d = [1, 0, 1]          -> votes T T T (3 votes)
VOTE_XS = [1.0, -0.25, 0.5, 1.0]
VOTE_VOTES = [[False] * 3, [True, False, False], [True, True, False], [True, True, True]]


@pytest.mark.parametrize(
    "vote_rule, end_t",
    [("any", 1), (1, 1), ("majority", 2), (2, 2), ("all", 3), (3, 3)],
)
def test_vote_rules_instant_three_peers(tiny, const_peer, vote_rule, end_t):
    _, steps = run(
        tiny, const_peer, [0.0, 1.0, 2.0], VOTE_XS, horizon=10,
        threshold=1.1, start_step=0, rule="instant", vote_rule=vote_rule,
    )
    assert len(steps) == end_t + 1
    dist = distances_1d(VOTE_XS, [0.0, 1.0, 2.0], end_t + 1)
    expected = by_hand(dist, 1.1, 0, "instant", vote_rule=vote_rule)
    assert [e[2] for e in expected] == VOTE_VOTES[: end_t + 1]
    check_steps(steps, dist, expected)


@pytest.mark.parametrize("vote_rule, end_t", [("any", 1), (1, 1), (2, 1), ("majority", 2), (3, 2), ("all", None)])
def test_majority_of_four_needs_three_votes(tiny, const_peer, vote_rule, end_t):
    """Peers at 0, 1, 2, 10; instant, r0 = 1.1, tS = 0; x = 5, 0.25, 1, 1, ...
    t=1: d = [0.25, 0.75, 1.75, 9.75] -> 2 votes: not a majority of 4;
    t=2: d = [1, 0, 1, 9] -> 3 votes: majority. peer_3 never votes, so "all" never ends it."""
    xs = [5.0, 0.25, 1.0]
    horizon = 8
    _, steps = run(
        tiny, const_peer, [0.0, 1.0, 2.0, 10.0], xs, horizon=horizon,
        threshold=1.1, start_step=0, rule="instant", vote_rule=vote_rule,
    )
    n = horizon if end_t is None else end_t + 1
    assert len(steps) == n
    dist = distances_1d(xs, [0.0, 1.0, 2.0, 10.0], n)
    expected = by_hand(dist, 1.1, 0, "instant", vote_rule=vote_rule)
    assert [sum(e[2]) for e in expected[:3]] == [0, 2, 3][:n]
    check_steps(steps, dist, expected)


# cumulative, tS = 0, r0 = 0.5, b = 0.3, peers at 0 and 1, x = 0.25, 1, 0, 0, 0, ...
#   t=0: d = [0.25, 0.75]  u = [0.25, 0.75]    U = 0.25   S_U = -0.25   S_0 = -0.25   S_1 = +0.25
#   t=1: d = [1, 0]        u = [0.625, 0.375]  U = 0.375  S_U = -0.375 (<= -0.3: "any" ends here)
#                                                          S_0 = -0.125  S_1 = +0.125 (no votes!)
#   t=2: d = [0, 1]        u = [1.25/3, 1.75/3]            S_0 = -0.2083 S_1 = +0.2083
#   t=3: d = [0, 1]        u = [0.3125, 0.6875]            S_0 = -0.3958 (peer_0 votes: k = 1 ends)
#   later: u_0 -> 0, u_1 -> 1, so only peer_0 ever votes: "majority" (2 of 2) and "all" never end.
CUM_XS = [0.25, 1.0, 0.0]


@pytest.mark.parametrize("vote_rule, end_t", [("any", 1), (1, 3), (2, None), ("majority", None), ("all", None)])
def test_vote_rules_cumulative_uses_each_peers_own_sum(tiny, const_peer, vote_rule, end_t):
    horizon = 12
    _, steps = run(
        tiny, const_peer, [0.0, 1.0], CUM_XS, horizon=horizon,
        threshold=0.5, start_step=0, bound=0.3, vote_rule=vote_rule,
    )
    n = horizon if end_t is None else end_t + 1
    assert len(steps) == n
    dist = distances_1d(CUM_XS, [0.0, 1.0], n)
    expected = by_hand(dist, 0.5, 0, "cumulative", b=0.3, vote_rule=vote_rule)
    assert [e[1] for e in expected[:2]] == [0.25, 0.375]
    assert [e[2] for e in expected[:4]] == ([[False, False]] * 3 + [[True, False]])[:n]
    if n > 4:
        assert all(e[2] == [True, False] for e in expected[3:])
    check_steps(steps, dist, expected)


# ---------------------------------------------------------------------- metric and resets
def test_l1_and_l2_distances(tiny, const_peer):
    """Learner [0.375, 0.5] vs peer [0, 0]: L2 = 0.625, L1 = 0.875 (both exact in binary)."""
    for metric, expected in (("l2", 0.625), ("l1", 0.875)):
        par = parallel_env(tiny(), [const_peer([0.0, 0.0])], constraint=ConstraintSpec(threshold=0.1, metric=metric))
        par.reset(seed=0)
        _, _, _, _, infos = par.step({LEARNER: np.array([0.375, 0.5])})
        assert infos["peer_0"]["distance"] == expected
        assert infos[LEARNER]["uniqueness"] == expected


def test_reset_clears_the_running_statistics(tiny, const_peer):
    """The same script after a reset (at the end, or mid-episode) gives the same trace."""
    xs = [1.5] * 4 + [0.0]
    par = parallel_env(tiny(), [const_peer([0.0, 0.0]), const_peer([3.0, 0.0])],
                       constraint=ConstraintSpec(threshold=1.0, rule="average", start_step=2))

    def episode(n=50):
        par.reset(seed=0)
        out = []
        for t in range(n):
            _, _, terms, _, infos = par.step({LEARNER: np.array([xs[min(t, 4)], 0.0])})
            out.append((infos[LEARNER]["uniqueness"], infos["peer_0"]["uniqueness"], terms[LEARNER]))
            if not par.agents:
                break
        return out

    first = episode()
    assert len(first) == 7 and first[-1][2]
    assert episode() == first
    episode(n=5)  # interrupted half-way ...
    assert episode() == first  # ... leaves nothing behind


@pytest.mark.parametrize("rule", ["cumulative", "average", "instant"])
@pytest.mark.parametrize("vote_rule", ["any", "majority", "all", 1, 2])
@pytest.mark.parametrize("metric", ["l2", "l1"])
def test_random_scripts_match_the_hand_rules(tiny, const_peer, rule, vote_rule, metric):
    """Random 2-D peers and learner scripts: every info value at every step follows the rules."""
    rng = np.random.default_rng(zlib.crc32(f"{rule}/{vote_rule}/{metric}".encode()))
    ends = []
    for trial in range(6):
        m = 3
        positions = rng.normal(size=(m, 2))
        xs = rng.normal(size=(40, 2))
        if metric == "l2":
            dist = [[math.hypot(x[0] - p[0], x[1] - p[1]) for p in positions] for x in xs]
        else:
            dist = [[float(abs(x[0] - p[0]) + abs(x[1] - p[1])) for p in positions] for x in xs]
        # r0 around the typical distance to the peer whose vote decides (the nearest for "any",
        # the farthest for "all"), so that some episodes end and some do not
        needed = {"any": 1, 1: 1, 2: 2, "majority": 2, "all": 3}[vote_rule]
        per_peer = sorted(sum(row[j] for row in dist) / len(dist) for j in range(m))
        r0 = float(rng.uniform(0.6, 1.4)) * per_peer[needed - 1]
        ts = int(rng.integers(0, 5))
        b = float(rng.uniform(0.05, 1.0))
        peers = [const_peer(p) for p in positions]
        par = parallel_env(tiny(), peers, constraint=ConstraintSpec(threshold=r0, rule=rule, start_step=ts, bound=b, metric=metric, vote_rule=vote_rule))
        par.reset(seed=trial)
        steps = []
        for x in xs:
            steps.append(par.step({LEARNER: x}))
            if not par.agents:
                break
        expected = by_hand(dist, r0, ts, rule, b=b, vote_rule=vote_rule)
        check_steps(steps, dist[: len(expected)], expected)
        ends.append(len(steps) if steps[-1][2][LEARNER] else None)
    # the random scripts are not vacuous: at least one trial ends by the constraint mid-way
    assert any(e is not None and e > 1 for e in ends), ends
