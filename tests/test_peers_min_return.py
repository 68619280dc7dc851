"""--peers-min-return: a policy whose evaluation return is below the bar is nobody's peer."""

from __future__ import annotations

import numpy as np
import pytest

from agents import train_population
from agents.training.run import PopulationRun
from helpers import small_population_config
from ipd_zoo import FrozenMLP, Population


def _store(path, returns, sampled=None):
    """A Hopper store with one random member per entry of ``returns`` (``None``: no final_return);
    the members whose index is in ``sampled`` carry a state sample."""
    from ipd_zoo.peers.states import StateSample

    store = Population(path, task="Hopper-v5", create=True)
    rng = np.random.default_rng(0)
    for i, value in enumerate(returns):
        metadata = {"task": "Hopper-v5"} if value is None else {"task": "Hopper-v5", "final_return": value}
        states = StateSample.from_visits(rng.normal(size=(40, 11)), np.arange(40)) if i in (sampled or ()) else None
        store.freeze(FrozenMLP([rng.normal(size=(11, 3))], [np.zeros(3)], ["tanh"]), metadata=metadata,
                     states=states)
    store.close()
    return path


def test_seeded_peers_below_the_bar_are_left_out_and_said_so(tmp_path):
    peers = _store(tmp_path / "ppo", [3044.0, 1136.0, 2500.0])
    said = []
    run = PopulationRun(small_population_config(tmp_path / "run", peers_from=str(peers), peers_min_return=2000),
                        log=said.append)
    try:
        assert len(run.seed_peers) == 2
        assert [e["name"] for e in run.trained_against(0)] == ["member_000", "member_002"]
        assert any("member_001" in line and "1136.0" in line and "left out" in line for line in said)
    finally:
        run.close()
    everyone = PopulationRun(small_population_config(tmp_path / "run2", peers_from=str(peers)))
    try:
        assert len(everyone.seed_peers) == 3  # without the flag, every promoted member is a peer
    finally:
        everyone.close()


def test_a_seeded_peer_without_a_return_is_refused_by_name(tmp_path):
    peers = _store(tmp_path / "ppo", [3044.0, None])
    with pytest.raises(ValueError, match="peer 'member_001' .* records no evaluation return"):
        PopulationRun(small_population_config(tmp_path / "run", peers_from=str(peers), peers_min_return=2000))


def test_a_left_out_peer_need_not_carry_states_for_the_state_metric(tmp_path):
    peers = _store(tmp_path / "ppo", [3044.0, 1136.0], sampled=[0])  # the faller has no sample
    with pytest.raises(ValueError, match="peer 'member_001' .* carries no state sample"):
        PopulationRun(small_population_config(tmp_path / "all", peers_from=str(peers), metric="state"))
    run = PopulationRun(small_population_config(tmp_path / "kept", peers_from=str(peers), metric="state",
                                                peers_min_return=2000), log=lambda _: None)
    run.close()


def test_auto_threshold_is_measured_on_the_kept_peers_only(tmp_path):
    from agents.training.thresholds import auto_threshold

    every = Population(_store(tmp_path / "three", [3000.0, 500.0, 2500.0]), create=False)
    kept = auto_threshold(every, "Hopper-v5", episodes=1, names={"member_000", "member_002"})
    two = Population(tmp_path / "two", task="Hopper-v5", create=True)
    for name in ("member_000", "member_002"):
        two.freeze(every[name].policy, metadata=every[name].metadata)
    two.close()
    assert kept == auto_threshold(Population(tmp_path / "two", create=False), "Hopper-v5", episodes=1)
    assert kept != auto_threshold(every, "Hopper-v5", episodes=1)
    with pytest.raises(ValueError, match="at least 2 members in .* at or above --peers-min-return, found 1"):
        PopulationRun(small_population_config(tmp_path / "run", peers_from=str(tmp_path / "three"), threshold="auto",
                                              peers_min_return=2800), log=lambda _: None)


def test_the_bar_must_be_a_number():
    with pytest.raises(ValueError, match="--peers-min-return must be a finite number"):
        small_population_config("unused", peers_min_return=float("nan")).validate()


@pytest.mark.slow
def test_a_member_below_the_bar_stays_in_the_population_but_is_no_peer(tmp_path):
    """Nothing returns 1e9 after 2048 steps: member 0 is kept, not promoted, so member 1 has no peers."""
    out = tmp_path / "run"
    summary = train_population(small_population_config(out, peers_min_return=1e9), log=lambda _: None)
    m0, m1 = summary["members"]
    assert (m0["promoted"], m1["promoted"]) == (False, False)
    assert m1["num_peers"] == 0 and m1["uniqueness_to_peers"] is None
    store = Population(out / "population", create=False)
    assert len(store) == 2 and store.peers() == []
    plain = train_population(small_population_config(tmp_path / "plain"), log=lambda _: None)
    assert plain["members"][1]["num_peers"] == 1 and plain["members"][1]["promoted"]
