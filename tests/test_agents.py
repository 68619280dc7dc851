"""Learners and population training: PPO learns, IPD/WSR/TNB run, resume and determinism."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode

from agents import PPO, PPOConfig, bisector
from agents.training import PopulationConfig, PopulationRun, train_population
from helpers import small_population_config
from ipd_zoo import Population, SocialInfluenceVectorEnv, make_vector_task

ROOT = Path(__file__).resolve().parents[1]
TIMING_FIELDS = {"sps"}


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _small(tmp_path: Path, **overrides) -> PopulationConfig:
    return small_population_config(tmp_path / "run", **overrides)


# ---------------------------------------------------------------------- TNB's bisector
def test_bisector_aligned_gradients_follow_the_bisector():
    f = np.array([1.0, 0.0])
    g = np.array([3.0, 3.0])  # 45 degrees, a longer vector
    p = bisector(f, g)
    np.testing.assert_allclose(p, f + g / np.linalg.norm(g))  # |f| (f_hat + g_hat)
    cos = lambda a, b: a @ b / (np.linalg.norm(a) * np.linalg.norm(b))  # noqa: E731
    assert cos(p, f) == pytest.approx(cos(p, g))  # equal angles: the bisector


def test_bisector_conflicting_gradients_do_not_decrease_novelty():
    f = np.array([1.0, 0.0])
    g = np.array([-1.0, 1.0])  # 135 degrees apart
    p = bisector(f, g)
    np.testing.assert_allclose(p, [0.5, 0.5])
    assert abs(p @ g) < 1e-12  # orthogonal to the novelty gradient
    assert p @ f > 0  # still improves the task


def test_bisector_zero_novelty_gradient_is_plain_task_gradient():
    f = np.array([0.3, -0.2, 0.1])
    np.testing.assert_array_equal(bisector(f, np.zeros(3)), f)


# ---------------------------------------------------------------------- PPO
def test_ppo_rejects_bad_config():
    with pytest.raises(ValueError, match="not divisible"):
        PPOConfig(num_envs=3, num_steps=10, num_minibatches=4).validate()
    with pytest.raises(ValueError, match="num_steps"):
        PPOConfig(num_steps=0).validate()


@pytest.mark.slow
def test_ppo_learns_inverted_pendulum():
    """A fixed seed balances the pendulum within a small budget (random policy: ~5)."""
    cfg = PPOConfig(num_envs=4, num_steps=256, num_minibatches=8)
    envs = SocialInfluenceVectorEnv(make_vector_task("InvertedPendulum-v5", 4, keep_task_info=False))
    ppo = PPO(envs, cfg, total_timesteps=40_960, seed=1)
    returns = []
    for _ in range(ppo.num_iterations):
        m = ppo.train_iteration()
        if math.isfinite(m["episode_return_mean"]):
            returns.append(m["episode_return_mean"])
    envs.close()
    assert max(returns[-5:]) >= 200, returns


def test_truncation_bootstraps_but_termination_does_not():
    """HalfCheetah never terminates: every episode end is a truncation and gets a bootstrap."""
    cfg = PPOConfig(num_envs=2, num_steps=64, num_minibatches=2, update_epochs=1)
    envs = SocialInfluenceVectorEnv(make_vector_task("HalfCheetah-v5", 2, keep_task_info=False, max_episode_steps=50))
    ppo = PPO(envs, cfg, total_timesteps=128, seed=0)
    m = ppo.train_iteration()
    assert m["episodes"] == 2  # two 50-step episodes ended inside the 64-step batch
    assert m["early_ratio"] == 0.0
    envs.close()


def _plain_hopper(num_envs: int, **kwargs) -> gym.vector.SyncVectorEnv:
    return gym.vector.SyncVectorEnv([lambda: gym.make("Hopper-v5")] * num_envs, **kwargs)


def test_ppo_trains_on_a_plain_gymnasium_vector_env():
    """No social env: no uniqueness (nan), no constraint ends (early ratio 0), and PPO still learns."""
    envs = _plain_hopper(2, autoreset_mode=AutoresetMode.SAME_STEP)
    cfg = PPOConfig(num_envs=2, num_steps=64, num_minibatches=2, update_epochs=1)
    ppo = PPO(envs, cfg, total_timesteps=3 * 128, seed=0)
    before = [p.detach().clone() for p in ppo.agent.parameters()]
    metrics = [ppo.train_iteration() for _ in range(ppo.num_iterations)]
    envs.close()
    assert [m["global_step"] for m in metrics] == [128, 256, 384]
    assert all(math.isnan(m["uniqueness_mean"]) for m in metrics)
    assert sum(m["episodes"] for m in metrics) > 0  # random Hopper episodes last ~20-60 steps
    assert all(m["early_ratio"] == 0.0 for m in metrics if m["episodes"])
    assert all(math.isfinite(m["policy_loss"]) and math.isfinite(m["value_loss"]) for m in metrics)
    assert any(not torch.equal(a, b) for a, b in zip(before, ppo.agent.parameters()))


def test_ppo_refuses_other_autoreset_modes_and_discrete_actions():
    envs = _plain_hopper(2)  # Gymnasium's default: NEXT_STEP
    with pytest.raises(ValueError, match=r"autoreset_mode=AutoresetMode\.SAME_STEP"):
        PPO(envs, PPOConfig(num_envs=2, num_steps=64, num_minibatches=2), total_timesteps=128)
    envs.close()
    discrete = gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1")], autoreset_mode=AutoresetMode.SAME_STEP)
    with pytest.raises(ValueError, match="Box"):
        PPO(discrete, PPOConfig(num_envs=1, num_steps=64, num_minibatches=2), total_timesteps=128)
    discrete.close()


class _RecordingVectorEnv(gym.vector.SyncVectorEnv):
    """A plain vector env that takes the learner's deterministic actions, as the social env does."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.deterministic: list[np.ndarray] = []
        self.executed: list[np.ndarray] = []

    def set_deterministic_actions(self, actions):
        self.deterministic.append(np.array(actions))

    def step(self, actions):
        self.executed.append(np.array(actions))
        return super().step(actions)


def test_ppo_hands_the_tanh_mean_over_before_each_step():
    envs = _RecordingVectorEnv([lambda: gym.make("Hopper-v5")] * 2, autoreset_mode=AutoresetMode.SAME_STEP)
    ppo = PPO(envs, PPOConfig(num_envs=2, num_steps=8, num_minibatches=2, update_epochs=1), total_timesteps=16)
    ppo.train_iteration()
    envs.close()
    assert len(envs.deterministic) == len(envs.executed) == 8
    means, executed = np.stack(envs.deterministic), np.stack(envs.executed)
    assert np.abs(means).max() < 1.0  # a tanh mean, not a sample
    assert not np.allclose(means, executed)  # the executed actions carry the sampling noise


def test_reward_stream_hook_must_match_the_value_heads():
    envs = _plain_hopper(2, autoreset_mode=AutoresetMode.SAME_STEP)
    cfg = PPOConfig(num_envs=2, num_steps=8, num_minibatches=2, update_epochs=1)
    ppo = PPO(envs, cfg, total_timesteps=16, reward_streams=lambda r, u: [r], num_values=2)
    with pytest.raises(ValueError, match="1 streams for 2 value heads"):
        ppo.train_iteration()
    envs.close()


# ---------------------------------------------------------------------- population methods
@pytest.mark.slow
def test_ipd_second_member_sees_constraint_terminations(tmp_path):
    # L2 distances between actions in [-1, 1]^3 are at most 2*sqrt(3) < 4: r0 = 4 always binds.
    summary = train_population(_small(tmp_path, threshold=4.0, timesteps=4096), log=lambda s: None)
    run = Path(summary["config"]["out"])
    store = Population(run / "population", create=False)
    assert [m.name for m in store.members()] == ["member_000", "member_001"]
    assert len(store.peers()) == 2
    rows = _rows(run / "metrics.csv")
    first = [float(r["early_ratio"]) for r in rows if r["member"] == "0" and r["early_ratio"] != "nan"]
    second = [float(r["early_ratio"]) for r in rows if r["member"] == "1" and r["early_ratio"] != "nan"]
    assert first and all(x == 0.0 for x in first)
    assert second and all(x > 0.0 for x in second)
    assert store["member_001"].metadata["num_peers"] == 1
    on_disk = json.loads((run / "summary.json").read_text())
    assert len(on_disk["members"]) == 2
    for member in on_disk["members"]:
        assert member["uniqueness_min"] is not None and member["uniqueness_min"] > 0
        assert member["eval_return_mean"] is not None


@pytest.mark.slow
@pytest.mark.parametrize("method", ["wsr", "tnb"])
def test_reward_shaping_baselines_run_end_to_end(tmp_path, method):
    summary = train_population(_small(tmp_path, method=method, threshold=1.0), log=lambda s: None)
    assert [m["index"] for m in summary["members"]] == [0, 1]
    rows = _rows(Path(summary["config"]["out"]) / "metrics.csv")
    # WSR and TNB shape the learning signal but never end episodes by the constraint.
    assert all(r["early_ratio"] in ("0", "nan") for r in rows)
    # The second member has a peer, so its uniqueness is measured.
    assert any(r["member"] == "1" and r["uniqueness_mean"] != "nan" for r in rows)


@pytest.mark.slow
def test_ppo_population_is_independent_seeds(tmp_path):
    summary = train_population(_small(tmp_path, method="ppo"), log=lambda s: None)
    store = Population(Path(summary["config"]["out"]) / "population", create=False)
    assert [m.metadata["num_peers"] for m in store.members()] == [0, 0]
    assert store[0].metadata["seed"] != store[1].metadata["seed"]


@pytest.mark.slow
def test_resume_after_interruption(tmp_path, monkeypatch):
    cfg = _small(tmp_path, timesteps=3072, num_envs=4, num_steps=256)  # 3 iterations per member
    calls = {"n": 0}
    original = PPO.train_iteration

    def crashing(self):
        calls["n"] += 1
        if calls["n"] == 5:  # second iteration of the second member
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(PPO, "train_iteration", crashing)
    with pytest.raises(KeyboardInterrupt):
        train_population(cfg, log=lambda s: None)
    store = Population(Path(cfg.out) / "population", create=False)
    assert [m.name for m in store.members()] == ["member_000"]  # readable, first member kept

    monkeypatch.setattr(PPO, "train_iteration", original)
    logs: list[str] = []
    summary = train_population(cfg, log=logs.append)
    assert any("member_000: already in the store" in line for line in logs)
    assert any("member_001: resuming at iteration 1/3" in line for line in logs)
    store = Population(Path(cfg.out) / "population", create=False)
    assert [m.name for m in store.members()] == ["member_000", "member_001"]
    assert store[1].metadata["steps"] == 3072
    rows = _rows(Path(cfg.out) / "metrics.csv")
    keys = [(r["member"], r["iteration"]) for r in rows]
    assert keys == [("0", "1"), ("0", "2"), ("0", "3"), ("1", "1"), ("1", "2"), ("1", "3")]
    assert len(summary["members"]) == 2


@pytest.mark.slow
def test_same_seed_same_metrics(tmp_path):
    a = _small(tmp_path / "a", threshold=1.0, timesteps=2048)
    b = _small(tmp_path / "b", threshold=1.0, timesteps=2048)
    train_population(a, log=lambda s: None)
    train_population(b, log=lambda s: None)
    rows_a, rows_b = _rows(Path(a.out) / "metrics.csv"), _rows(Path(b.out) / "metrics.csv")
    assert len(rows_a) == 4  # 2 members x 2 iterations of 1024 steps
    for ra, rb in zip(rows_a, rows_b):
        assert {k: v for k, v in ra.items() if k not in TIMING_FIELDS} == {
            k: v for k, v in rb.items() if k not in TIMING_FIELDS
        }
    pa = Population(Path(a.out) / "population", create=False)
    pb = Population(Path(b.out) / "population", create=False)
    obs = np.random.default_rng(0).normal(size=(16, 11))
    for ma, mb in zip(pa.members(), pb.members()):
        np.testing.assert_array_equal(ma.policy(obs), mb.policy(obs))


# ---------------------------------------------------------------------- bad settings
@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"env": "NoSuchEnv-v0"}, "unknown environment"),
        ({"method": "dqn"}, "unknown method"),
        ({"timesteps": -5}, "timesteps"),
        ({"members": 0}, "members"),
        ({"threshold": -1.0}, "threshold"),
        ({"threshold": "auto"}, "needs --peers-from"),
        ({"select": "worst"}, "select"),
        ({"ppo": {"learning_rte": 1e-3}}, "unknown PPO settings"),
    ],
)
def test_bad_settings_are_refused(tmp_path, overrides, message):
    with pytest.raises(ValueError, match=message):
        PopulationRun(_small(tmp_path, **overrides))


def test_peers_from_another_task_is_refused(tmp_path):
    other = Population(tmp_path / "walkers", task="Walker2d-v5", create=True)
    rng = np.random.default_rng(0)
    from ipd_zoo import FrozenMLP

    other.freeze(FrozenMLP([rng.normal(size=(17, 6))], [np.zeros(6)], ["tanh"]), metadata={"task": "Walker2d-v5"})
    with pytest.raises(ValueError, match="Walker2d-v5"):
        PopulationRun(_small(tmp_path, peers_from=str(tmp_path / "walkers")))


def test_changed_settings_on_resume_are_refused(tmp_path):
    PopulationRun(_small(tmp_path))
    with pytest.raises(ValueError, match="other settings"):
        PopulationRun(_small(tmp_path, seed=3))


def test_cli_reports_bad_flags_clearly(tmp_path):
    script = ROOT / "scripts" / "train_population.py"
    bad_method = subprocess.run(
        [sys.executable, str(script), "--method", "dqn", "--out", str(tmp_path / "x")], capture_output=True, text=True
    )
    assert bad_method.returncode == 2 and "invalid choice: 'dqn'" in bad_method.stderr
    bad_env = subprocess.run(
        [sys.executable, str(script), "--env", "Nope-v9", "--out", str(tmp_path / "y")], capture_output=True, text=True
    )
    assert bad_env.returncode == 2 and "unknown environment 'Nope-v9'" in bad_env.stderr


@pytest.mark.slow
def test_cli_smoke_run_prints_the_member_table(tmp_path):
    script = ROOT / "scripts" / "train_population.py"
    out = tmp_path / "smoke"
    args = [sys.executable, str(script), "--env", "Hopper-v5", "--members", "2", "--timesteps", "512"]
    args += ["--num-envs", "2", "--num-steps", "128", "--eval-episodes", "2", "--out", str(out), "--no-progress"]
    args += ["--ppo", '{"num_minibatches": 2, "update_epochs": 1}']
    done = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "IPD population on Hopper-v5" in done.stdout
    assert "U to its peers" in done.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert [m["index"] for m in summary["members"]] == [0, 1]
    assert (out / "tensorboard" / "member_001").is_dir()


@pytest.mark.slow
def test_sigkill_mid_run_then_same_command_resumes(tmp_path):
    """Kill the real program while the second member trains, rerun the same command."""
    import os
    import signal
    import time

    out = tmp_path / "killed"
    args = [sys.executable, str(ROOT / "scripts" / "train_population.py"), "--members", "2", "--timesteps", "8192"]
    args += ["--num-envs", "4", "--num-steps", "256", "--checkpoint-every", "1", "--eval-episodes", "2"]
    args += ["--out", str(out), "--no-progress", "--ppo", '{"num_minibatches": 4, "update_epochs": 2}']
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    ckpt = out / "checkpoints" / "member_001.pt"
    deadline = time.time() + 240
    while not ckpt.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert [m.name for m in Population(out / "population", create=False).members()] == ["member_000"]

    done = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "member_000: already in the store, skipped" in done.stdout
    assert "member_001: resuming at iteration" in done.stdout
    store = Population(out / "population", create=False)
    assert [m.name for m in store.members()] == ["member_000", "member_001"]
    rows = _rows(out / "metrics.csv")
    keys = [(r["member"], r["iteration"]) for r in rows]
    assert keys == [(m, str(i)) for m in ("0", "1") for i in range(1, 9)]  # no gap, no duplicate
