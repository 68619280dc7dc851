"""The critic's half of the update on a second process changes no number, and the process
never outlives its learner or hangs it."""

from __future__ import annotations

import gc
import os
import signal

import numpy as np
import pytest

from agents.learn import critic_process
from agents.training import train_population
from agents.training.config import PopulationConfig
from agents.learn.gradient_steps import bisector_gradient
from agents.learn.ppo import PPO
from agents.learn.ppo_config import PPOConfig
from ipd_zoo.envs.vector import make_vector_task
from helpers import small_population_config

pytestmark = pytest.mark.skipif(not critic_process.supported(), reason="the critic process needs Linux on x86-64")

SMALL = dict(num_envs=2, num_steps=64, num_minibatches=4, update_epochs=2, actor_hidden=(16, 16),
             critic_hidden=(24, 24))


def learner(two: bool, iterations: int = 3, threads: int = 1, **settings) -> PPO:
    extra = {k: settings.pop(k) for k in ("num_values", "reward_streams", "gradient_step") if k in settings}
    cfg = PPOConfig(**{**SMALL, **settings})
    envs = make_vector_task("Hopper-v5", cfg.num_envs, keep_task_info=False, physics_threads=threads)
    return PPO(envs, cfg, cfg.batch_size * iterations, seed=7, critic_process=two, **extra)


def train(ppo: PPO, iterations: int) -> list[dict]:
    rows = []
    for _ in range(iterations):
        row = ppo.train_iteration()
        for timing in ("sps", "sample_time_s", "update_time_s"):
            row.pop(timing)
        rows.append(row)
    return rows


def alive(pid: int) -> bool:
    try:
        done, _ = os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        return False
    return done == 0


@pytest.mark.parametrize("settings", [
    {},
    {"ent_coef": 0.01, "clip_vloss": False, "vf_coef": 0.3, "max_grad_norm": 0.05},  # the clip scales every step
    {"target_kl": 0.001},  # epochs cut short
    {"num_values": 2, "reward_streams": lambda reward, uniqueness: [reward, 0.5 * reward]},  # two value heads
    {"num_values": 2, "reward_streams": lambda reward, uniqueness: [reward, -reward], "max_grad_norm": 0.01,
     "norm_adv": False, "anneal_clip": True},
])
def test_the_same_training_bit_for_bit(settings):
    serial, two = learner(False, threads=1, **dict(settings)), learner(True, threads=2, **dict(settings))
    assert two.parallel_update and not serial.parallel_update
    assert train(serial, 3) == train(two, 3)
    assert np.array_equal(serial.agent.flat.values, two.agent.flat.values)
    assert np.array_equal(serial.optimizer.exp_avg_sq, two.optimizer.exp_avg_sq)
    two.close()


def test_a_checkpoint_resumes_the_same_on_either():
    source = learner(False, iterations=4)
    train(source, 2)
    state = source.state_dict()
    serial, two = learner(False, iterations=4), learner(True, iterations=4)
    serial.load_state_dict(state)
    two.load_state_dict(state)
    assert train(serial, 2) == train(two, 2)
    assert np.array_equal(serial.agent.flat.values, two.agent.flat.values)
    two.close()


def test_after_close_the_updates_run_serially_with_the_same_numbers():
    ppo, reference = learner(True, iterations=4), learner(False, iterations=4)
    assert train(ppo, 1) == train(reference, 1)
    ppo.close()
    assert ppo._critic is None and ppo.updates_in_two == 1
    assert train(ppo, 2) == train(reference, 2)
    assert np.array_equal(ppo.agent.flat.values, reference.agent.flat.values)


def test_the_vectors_must_be_shared():
    ppo = learner(False)
    with pytest.raises(ValueError, match="not in shared memory"):
        critic_process.CriticProcess(ppo.agent, ppo.optimizer, ppo.cfg.batch_size, ppo.cfg.max_grad_norm)


def test_tnb_steps_serially():
    ppo = learner(True, num_values=2, reward_streams=lambda r, u: [r, r], gradient_step=bisector_gradient)
    assert not ppo.parallel_update and ppo._critic is None


def test_the_process_ends_with_close_and_with_its_learner():
    ppo = learner(True)
    pid = ppo._critic.pid
    train(ppo, 1)
    ppo.close()
    assert not alive(pid)
    ppo = learner(True)
    pid = ppo._critic.pid
    del ppo
    gc.collect()
    assert not alive(pid)


def test_a_dead_critic_process_is_an_error_not_a_hang():
    ppo = learner(True)
    train(ppo, 1)
    os.kill(ppo._critic.pid, signal.SIGKILL)
    os.waitpid(ppo._critic.pid, 0)
    with pytest.raises(critic_process.CriticProcessError, match="critic process"):
        ppo.train_iteration()


def test_an_interrupted_update_goes_on_serially(monkeypatch):
    ppo, reference = learner(True, iterations=4), learner(False, iterations=4)
    assert train(ppo, 1) == train(reference, 1)
    pid = ppo._critic.pid
    real, calls = critic_process.CriticProcess.gradient_scale, []

    def interrupted(self):
        calls.append(1)
        if len(calls) == 3:  # between the two halves of a step
            raise KeyboardInterrupt
        return real(self)

    monkeypatch.setattr(critic_process.CriticProcess, "gradient_scale", interrupted)
    with pytest.raises(KeyboardInterrupt):
        ppo.train_iteration()
    assert ppo._critic is None and not alive(pid)
    train(ppo, 1)  # no hang: the next update is serial


def test_an_interrupt_while_ending_an_update_hangs_nothing(monkeypatch):
    ppo = learner(True)
    pid = ppo._critic.pid

    def interrupted(self):
        self._seq += 1  # the counter moved, the critic process was never told: the worst moment
        raise KeyboardInterrupt

    monkeypatch.setattr(critic_process.CriticProcess, "finish", interrupted)
    with pytest.raises(KeyboardInterrupt):
        ppo.train_iteration()
    assert ppo._critic is None and not alive(pid)
    ppo.close()


def test_closing_a_process_that_waits_mid_update_kills_it():
    ppo = learner(True)
    critic = ppo._critic
    critic.begin(0.2, 0.5, True, 32)
    critic.start(0)  # the critic process computes, then waits for a scale that never comes
    critic.close()
    assert not alive(critic.pid)


def _metrics(run) -> list[dict[str, str]]:
    import csv

    with open(run / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in row.items() if k not in ("sps", "sample_time_s", "update_time_s")}
                for row in csv.DictReader(fh)]


def test_a_population_trains_the_same_on_one_core_or_two_and_resumes_across(tmp_path):
    settings = dict(members=2, select="eval", select_every=1, select_from=0.0, select_episodes=1)
    one = small_population_config(tmp_path / "one", cores=1, **settings)
    summary_one = train_population(one, log=lambda _: None)
    two = small_population_config(tmp_path / "two", cores=2, **settings)
    assert two.cores_used == 2
    summary_two = train_population(two, log=lambda _: None)
    assert _metrics(tmp_path / "one") == _metrics(tmp_path / "two")
    returns = [[(m["eval_return_mean"], m["selected_iteration"], m["uniqueness_min"]) for m in s["members"]]
               for s in (summary_one, summary_two)]
    assert returns[0] == returns[1]
    # --cores is free to change on resumption: growing the 1-core run with 2 cores is accepted
    grown = small_population_config(tmp_path / "one", cores=2, **{**settings, "members": 3})
    assert len(train_population(grown, log=lambda _: None)["members"]) == 3


def test_cores_is_checked_and_resolved():
    with pytest.raises(ValueError, match="--cores"):
        PopulationConfig(cores=-1).validate()
    assert PopulationConfig(cores=3).cores_used == 3
    assert PopulationConfig().cores_used in (1, 2)
