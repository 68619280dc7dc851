"""One metric registry (issue 15, item 3): a metric added with ``ipd_zoo.register_metric`` is
what every env view, evaluation, the report, the render watch and the command line compute,
checked against a hand computation; the registry refuses what it cannot use, in one clear line.

The metric here is L-infinity, ``max_i |a_i - b_i|``: on 3-D actions it differs from both
built-ins, so a view that fell back to L1 or L2 would be caught.
"""

from __future__ import annotations

import json
import subprocess
import textwrap
import warnings

import numpy as np
import pytest
from cli_helpers import PYTHON, assert_one_line_error

import ipd_zoo
from ipd_zoo import LEARNER, ConstraintSpec, SocialInfluenceVectorEnv, env, learner_env, make_vector_task, parallel_env

ACT = 3
STEPS = 12


def linf(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b).max(axis=-1)


def hand_linf(u, v) -> float:
    """``max_i |u_i - v_i|`` one number at a time."""
    return max(abs(float(x) - float(y)) for x, y in zip(u, v))


@pytest.fixture
def registered():
    """``linf`` in the registry for the test, removed afterwards (the registry is process-wide)."""
    ipd_zoo.register_metric("linf", linf)
    yield "linf"
    ipd_zoo.unregister_metric("linf")


@pytest.fixture
def peers(make_mlp):
    return [make_mlp(10 + j, 2, ACT, hidden=(6,), action_scale=[1.0, 2.0, 3.0]) for j in range(2)]


def mu_of(obs: np.ndarray) -> np.ndarray:
    """The learner's deterministic action, a fixed function of the observation."""
    return np.array([np.sin(obs[0]), 0.5 * obs[1], -0.25])


def expected(peers, obs: np.ndarray) -> list[float]:
    """Each peer's L-infinity distance to ``mu_of(obs)``, by hand."""
    mu = mu_of(obs)
    return [hand_linf(mu, peer(obs[None])[0]) for peer in peers]


def check_trace(trace, name: str) -> None:
    """Every step's distances, and ``U_t`` (the running mean's minimum over peers), are the hand ones."""
    assert len(trace) == STEPS, name
    sums = np.zeros(len(trace[0][1]))
    for t, (reported, hand, u) in enumerate(trace):
        np.testing.assert_allclose(reported, hand, rtol=1e-12, atol=1e-15, err_msg=f"{name}, t={t}")
        sums += hand
        assert u == pytest.approx(float((sums / (t + 1)).min()), rel=1e-12), f"{name}, t={t}"


def run_parallel(peers, tiny, **kw):
    par = parallel_env(tiny(ACT), peers, constraint=ConstraintSpec(threshold=0.01, metric="linf"), learner_policy=mu_of, **kw)
    obs, _ = par.reset(seed=1)
    trace = []
    for _ in range(STEPS):
        s = obs[LEARNER]
        obs, _, _, _, infos = par.step({LEARNER: np.zeros(ACT)})
        info = infos[LEARNER]
        got = info["peers"]["distance"] if "peers" in info else [infos[f"peer_{j}"]["distance"] for j in range(2)]
        trace.append((list(got), expected(peers, s), info["uniqueness"]))
    return trace


def run_aec(peers, tiny):
    aec = env(tiny(ACT), peers, constraint=ConstraintSpec(threshold=0.01, metric="linf"), learner_policy=mu_of, peers_as_agents=False)
    aec.reset(seed=1)
    trace, before = [], None
    for agent in aec.agent_iter(max_iter=STEPS + 1):
        obs, _, _, _, info = aec.last()
        if before is not None:  # the figures of the step played from ``before``
            trace.append((list(info["peers"]["distance"]), expected(peers, before), info["uniqueness"]))
        before = obs.copy()
        aec.step(np.zeros(ACT))
    return trace


def run_single(peers, tiny):
    single = learner_env(tiny(ACT), peers, constraint=ConstraintSpec(threshold=0.01, metric="linf"), learner_policy=mu_of)
    obs, _ = single.reset(seed=1)
    trace = []
    for _ in range(STEPS):
        s = obs
        obs, _, _, _, info = single.step(np.zeros(ACT))
        trace.append((list(info["peers"]["distance"]), expected(peers, s), info["uniqueness"]))
    return trace


def run_vector(peers, tiny):
    vec = SocialInfluenceVectorEnv(make_vector_task(tiny(ACT), 2), peers, constraint=ConstraintSpec(threshold=0.01, metric="linf"))
    obs, _ = vec.reset(seed=1)
    traces = ([], [])
    for _ in range(STEPS):
        mu = np.stack([mu_of(row) for row in obs])
        s = obs.copy()
        obs, _, _, _, info = vec.step(np.zeros((2, ACT)), mu)
        for k in range(2):
            traces[k].append((list(info["peer_distance"][k]), expected(peers, s[k]), float(info["uniqueness"][k])))
    return traces


def test_every_view_computes_the_registered_metric(registered, peers, tiny):
    views = {
        "parallel": run_parallel(peers, tiny),
        "parallel, learner-only": run_parallel(peers, tiny, peers_as_agents=False),
        "aec, learner-only": run_aec(peers, tiny),
        "learner_env": run_single(peers, tiny),
    }
    views["vector, copy 0"], views["vector, copy 1"] = run_vector(peers, tiny)
    for name, trace in views.items():
        check_trace(trace, name)
    # L-infinity is not what a fallback would give: L1 and L2 of these actions differ from it
    s = np.array([3.0, 0.4])
    mu, theirs = mu_of(s), peers[0](s[None])[0]
    assert abs(hand_linf(mu, theirs) - np.abs(mu - theirs).sum()) > 1e-3
    assert abs(hand_linf(mu, theirs) - np.sqrt(((mu - theirs) ** 2).sum())) > 1e-3


def test_evaluation_and_report_compute_the_registered_metric(registered, peers):
    from agents.reporting.report import pooled_uniqueness
    from ipd_zoo.envs.pipeline import uniqueness_to_peers

    rng = np.random.default_rng(4)
    states = rng.normal(size=(7, 2))
    policies = [*peers, lambda s: np.stack([mu_of(row) for row in s])]
    acts = [p(states) for p in policies]
    hand = np.array([[np.mean([hand_linf(x, y) for x, y in zip(acts[i], acts[j])]) for j in range(3)] for i in range(3)])

    assert ipd_zoo.population_distance(policies[0], policies[1], states, "linf") == pytest.approx(hand[0, 1], rel=1e-12)
    np.testing.assert_allclose(ipd_zoo.uniqueness_matrix(policies, states, "linf"), hand, rtol=1e-12)
    np.testing.assert_allclose(ipd_zoo.action_distance(acts[0], acts[2], "linf"),
                               [hand_linf(x, y) for x, y in zip(acts[0], acts[2])], rtol=1e-12)
    assert ipd_zoo.uniqueness(policies[2], peers, states, "linf") == pytest.approx(hand[2, :2].min(), rel=1e-12)
    # the run's uniqueness_to_peers, through the envs' pipeline
    spec = ConstraintSpec(threshold=0.1, metric="linf")
    assert uniqueness_to_peers(policies[2], peers, states, spec) == pytest.approx(hand[2, :2].min(), rel=1e-12)
    # the report's pooled matrix: every member's states pooled (here split in two)
    np.testing.assert_allclose(pooled_uniqueness(policies, [states[:4], states[4:], states[:0]], metric="linf"),
                               hand, rtol=1e-12)


@pytest.mark.slow
def test_the_render_watch_computes_the_registered_metric(registered):
    from agents.reporting import rendering

    try:
        rendering.check_gl()
    except rendering.RenderError as exc:
        pytest.skip(f"no off-screen GL: {exc}")
    mine, theirs = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.4, 0.2])

    def const(action):
        return lambda batch: np.tile(action, (len(batch), 1))

    episode = rendering.record_episode(const(mine), "Hopper-v5", max_steps=6, every=6, width=32, height=32,
                                       peers=[const(theirs)], threshold=0.01, constraint={"metric": "linf"})
    np.testing.assert_allclose(episode.uniqueness, [hand_linf(mine, theirs)] * 6, rtol=1e-12)
    assert hand_linf(mine, theirs) != pytest.approx(np.abs(mine - theirs).sum())


def test_the_spec_and_the_choices_read_the_registry(registered):
    spec = ConstraintSpec(threshold=0.1, metric="linf")
    assert ConstraintSpec.from_dict(spec.to_dict()) == spec
    choices = {f.name: f for f in ConstraintSpec.__dataclass_fields__.values()}["metric"].metadata["choices"]
    assert "linf" in choices and list(choices)[:2] == ["l2", "l1"] and "tv" not in choices
    ipd_zoo.unregister_metric("linf")
    try:
        assert "linf" not in choices  # a live view, not a copy
        with pytest.raises(ValueError, match=r"unknown metric 'linf'; expected one of \('l2', 'l1'"):
            ConstraintSpec(threshold=0.1, metric="linf")
    finally:
        ipd_zoo.register_metric("linf", linf)


def test_tv_is_the_discrete_tasks_and_not_a_constraint_metric():
    with pytest.raises(ValueError, match=r"metric 'tv' compares action probabilities .*Discrete tasks always use 'tv'"):
        ConstraintSpec(threshold=0.1, metric="tv")
    assert "tv" in ipd_zoo.metric_names() and "tv" not in ipd_zoo.metric_names("action")


@pytest.mark.parametrize(
    "name, fn, kwargs, error, match",
    [
        ("l2", linf, {}, ValueError, "metric 'l2' is built in and cannot be replaced"),
        ("l1", linf, {"replace": True}, ValueError, "metric 'l1' is built in"),
        ("Linf", linf, {}, ValueError, "a metric name must be lower-case"),
        ("", linf, {}, ValueError, "a metric name must be"),
        ("linf2", "max", {}, TypeError, "metric 'linf2': fn must be a callable"),
        ("linf2", linf, {"kind": "state"}, ValueError, r"unknown kind 'state'; expected one of \('action', 'probabilities'"),
        ("sum", lambda a, b: np.abs(a - b).sum(), {}, ValueError, r"metric 'sum': fn gave distances of shape \(\)"),
        ("neg", lambda a, b: -np.abs(a - b).sum(-1), {}, ValueError, "metric 'neg': fn gave negative"),
        ("off", lambda a, b: np.abs(a - b).sum(-1) + 1.0, {}, ValueError, "between identical inputs; expected 0"),
        ("nan", lambda a, b: np.abs(a - b).sum(-1) * np.nan, {}, ValueError, "negative or non-finite"),
        ("boom", lambda a, b: 1 / 0, {}, ValueError, "metric 'boom': fn failed on two arrays of shape \\(2, 3, 4\\): ZeroDivisionError"),
    ],
)
def test_register_metric_refuses_what_it_cannot_use(name, fn, kwargs, error, match):
    before = ipd_zoo.metric_names()
    with pytest.raises(error, match=match):
        ipd_zoo.register_metric(name, fn, **kwargs)
    assert ipd_zoo.metric_names() == before  # nothing half-registered


def test_a_taken_name_needs_replace_and_an_env_keeps_what_it_was_built_with(registered, tiny, const_peer):
    with pytest.raises(ValueError, match="metric 'linf' is already registered; pass replace=True"):
        ipd_zoo.register_metric("linf", linf)
    par = parallel_env(tiny(2), [const_peer([3.0, 1.0])], constraint=ConstraintSpec(threshold=0.01, metric="linf"))
    par.reset(seed=0)
    ipd_zoo.register_metric("linf", lambda a, b: 2 * np.abs(a - b).max(axis=-1), replace=True)
    infos = par.step({LEARNER: np.zeros(2)}, deterministic_action=np.zeros(2))[4]
    assert infos["peer_0"]["distance"] == 3.0  # resolved at construction
    fresh = parallel_env(tiny(2), [const_peer([3.0, 1.0])], constraint=ConstraintSpec(threshold=0.01, metric="linf"))
    fresh.reset(seed=0)
    assert fresh.step({LEARNER: np.zeros(2)}, deterministic_action=np.zeros(2))[4]["peer_0"]["distance"] == 6.0
    with pytest.raises(ValueError, match="metric 'l2' is built in and cannot be removed"):
        ipd_zoo.unregister_metric("l2")


def test_an_added_metric_that_misbehaves_later_is_named(registered, tiny, const_peer):
    calls = []

    def moody(a, b):  # right on the registration probe, wrong afterwards
        calls.append(a.shape)
        return linf(a, b) if len(calls) <= 2 else linf(a, b)[..., None]

    ipd_zoo.register_metric("moody", moody)
    try:
        par = parallel_env(tiny(2), [const_peer([1.0, 1.0])], constraint=ConstraintSpec(threshold=0.01, metric="moody"))
        par.reset(seed=0)
        with pytest.raises(ValueError, match=r"metric 'moody' gave distances of shape \(1, 1, 1\)"):
            par.step({LEARNER: np.zeros(2)}, deterministic_action=np.zeros(2))
    finally:
        ipd_zoo.unregister_metric("moody")


SCRIPT = textwrap.dedent(
    """
    import sys
    import numpy as np
    import ipd_zoo
    ipd_zoo.register_metric("linf", lambda a, b: np.abs(a - b).max(axis=-1))
    from agents.apps.train import main
    sys.exit(main(sys.argv[1:]))
    """
)


@pytest.mark.slow
def test_the_command_line_accepts_a_registered_metric(tmp_path):
    """``--metric linf`` passes once registered (the run then stops at the next bad setting)."""
    script = tmp_path / "train.py"
    script.write_text(SCRIPT)
    done = subprocess.run([PYTHON, str(script), "--metric", "linf", "--members", "0", "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=120)
    assert_one_line_error(done, "--members must be positive")
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_the_command_line_refuses_tv_and_unregistered_metrics(tmp_path):
    for bad in ("tv", "linf"):  # linf: not registered in this process
        done = subprocess.run([PYTHON, "-m", "agents.apps.train", "--metric", bad, "--out", str(tmp_path / "run")],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 2 and "Traceback" not in done.stderr
        assert f"argument --metric: invalid choice: '{bad}'" in done.stderr and "'l2', 'l1'" in done.stderr
        assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_a_run_trains_and_measures_under_a_registered_metric(tmp_path):
    """``--metric linf`` after registering it: the run's spec says linf, and the second member's
    ``uniqueness_to_peers`` is the hand-computed L-infinity ``D^rho`` to the first on its own states."""
    script = tmp_path / "train.py"
    script.write_text(SCRIPT)
    out = tmp_path / "run"
    argv = [PYTHON, str(script), "--env", "Hopper-v5", "--members", "2", "--timesteps", "512", "--num-envs", "2",
            "--num-steps", "256", "--eval-episodes", "1", "--metric", "linf", "--out", str(out), "--no-progress",
            "--ppo", json.dumps({"num_minibatches": 2, "update_epochs": 1})]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    store = ipd_zoo.Population(out / "population", create=False)
    first, second = store[0], store[1]
    assert second.metadata["constraint_spec"]["metric"] == "linf"
    states = np.load(out / "eval" / f"{second.name}.npz")["states"]
    hand = np.mean([hand_linf(x, y) for x, y in zip(second.policy(states), first.policy(states))])
    assert second.metadata["uniqueness_to_peers"] == pytest.approx(hand, rel=1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        l2 = ipd_zoo.population_distance(second.policy, first.policy, states, "l2")
    assert abs(l2 - hand) > 1e-6  # the old measurement (always L2) would not pass
