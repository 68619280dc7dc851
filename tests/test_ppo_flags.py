"""PPO's settings on the command line: one documented flag per PPOConfig field, ``--ppo JSON``
checked before anything is written, and the run records what trained."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import pytest

from agents.apps.train import build_parser, config_from_args
from agents.learn.ppo_config import PPOConfig
from agents.training.config import RUN_PPO_FLAGS
from cli_helpers import assert_one_line_error
from ipd_zoo import Population

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--members", "1", "--method", "ppo", "--timesteps", "512", "--num-envs", "2", "--num-steps", "256",
        "--eval-episodes", "1", "--no-progress"]


def _train(out: Path, *flags: str) -> subprocess.CompletedProcess:
    argv = [sys.executable, str(ROOT / "scripts" / "train_population.py"), "--out", str(out), *TINY, *flags]
    return subprocess.run(argv, capture_output=True, text=True, timeout=300)


def test_every_ppo_field_is_a_documented_flag(capsys):
    parser = build_parser()
    by_flag = {flag: action for action in parser._actions for flag in action.option_strings}
    for f in fields(PPOConfig):
        flag = RUN_PPO_FLAGS.get(f.name, f"--{f.name.replace('_', '-')}")
        assert flag in by_flag, flag
        assert by_flag[flag].help and "(default: " in by_flag[flag].help, flag
    args = vars(parser.parse_args(["--ent-coef", "0.01", "--no-norm-obs", "--critic-hidden", "32,16",
                                   "--target-kl", "none", "--ppo", '{"gamma": 0.995}']))
    config = config_from_args(args)
    assert config.ppo == {"gamma": 0.995, "ent_coef": 0.01, "norm_obs": False, "critic_hidden": (32, 16),
                          "target_kl": None}
    assert config.ppo_config().critic_hidden == (32, 16) and config.ppo_config().norm_obs is False


BAD_PPO = [
    ('{"num_envs": 4}', ["--ppo sets num_envs, which is the run's --num-envs: use --num-envs instead"]),
    ('{"actor_hidden": [32, 32]}', ["--ppo sets actor_hidden", "use --hidden instead"]),
    ('{"learning_rte": 0.001}', ["unknown PPO settings learning_rte", "valid keys: critic_hidden, learning_rate"]),
    ('{"ent_coef": "0.01"}', ["--ppo: ent_coef must be a finite number, got '0.01'"]),
    ('{"update_epochs": 2.5}', ["--ppo: update_epochs must be an integer, got 2.5"]),
]


@pytest.mark.parametrize("ppo, fragments", BAD_PPO)
def test_bad_ppo_settings_are_refused_by_the_config(tmp_path, ppo, fragments):
    from helpers import small_population_config

    with pytest.raises(ValueError) as info:
        small_population_config(tmp_path / "run", ppo=json.loads(ppo)).validate()
    assert all(f in str(info.value) for f in fragments), str(info.value)


@pytest.mark.slow
@pytest.mark.parametrize("ppo, fragments", BAD_PPO)
def test_bad_ppo_json_is_one_line_before_anything_is_written(tmp_path, ppo, fragments):
    out = tmp_path / "run"
    assert_one_line_error(_train(out, "--ppo", ppo), *fragments)
    assert not out.exists()


@pytest.mark.slow
def test_a_refused_ppo_json_leaves_the_directory_reusable_and_the_run_records_what_trained(tmp_path):
    out = tmp_path / "run"
    assert_one_line_error(_train(out, "--ppo", '{"num_envs": 4}'), "use --num-envs instead")
    assert_one_line_error(_train(out, "--update-epochs", "1", "--ppo", '{"update_epochs": 2}'),
                          "--ppo sets update_epochs and so does --update-epochs: give it once")
    assert not out.exists()
    done = _train(out, "--hidden", "32,32", "--update-epochs", "1", "--ppo", '{"num_minibatches": 2}')
    assert done.returncode == 0, done.stderr[-3000:]
    saved = json.loads((out / "run_config.json").read_text())
    assert saved["hidden"] == [32, 32] and saved["ppo"] == {"num_minibatches": 2, "update_epochs": 1}
    member = Population(out / "population", create=False).members()[0]
    assert member.metadata["hidden"] == [32, 32]
    assert [w.shape[1] for w in member.policy.weights[:-1]] == [32, 32]  # the network that trained


def test_an_old_run_config_whose_ppo_set_actor_hidden_resumes_with_it():
    from agents.training import PopulationConfig

    saved = PopulationConfig.from_saved({"hidden": [64, 64], "ppo": {"actor_hidden": [32, 32], "gamma": 0.99}})
    assert saved["hidden"] == [32, 32] and saved["ppo"] == {"gamma": 0.99}


def test_an_old_run_config_whose_ppo_set_the_batch_shape_is_refused_naming_the_flags_that_resume_it(tmp_path):
    """Before --ppo gave these up to --num-envs and --num-steps, it set them and they trained."""
    import json

    from agents.runs.run_dir import RunDirectory
    from agents.training import PopulationConfig

    old = PopulationConfig(out=str(tmp_path / "run"), hidden=(64, 64)).to_dict()  # that day's networks
    del old["ppo_resolved"]
    old["ppo"] = {"num_envs": 4, "num_steps": 128}
    run = RunDirectory(tmp_path / "run")
    run.create(old)
    saved = PopulationConfig.from_saved(json.loads(run.settings.read_text()))
    assert (saved["num_envs"], saved["num_steps"], saved["ppo"]) == (4, 128, {})
    assert saved["ppo_resolved"]["critic_hidden"] == [64, 64]  # LEGACY_PPO_DEFAULTS
    with pytest.raises(ValueError, match=r"\(hidden: \[64, 64\] -> \[128, 128\], num_envs: 4 -> 8, num_steps: 128 -> 256, "
                                         r"ppo_resolved.critic_hidden: \[64, 64\] -> \[128, 128\]\); resume it with "
                                         r"--hidden 64,64 --num-envs 4 --num-steps 128 --ppo '\{\"critic_hidden\": \[64, 64\]\}'"):
        run.check_settings(PopulationConfig(out=str(run.path)).to_dict(), PopulationConfig.from_saved)
    run.check_settings(PopulationConfig(out=str(run.path), num_envs=4, num_steps=128, hidden=(64, 64),
                                        ppo={"critic_hidden": [64, 64]}).to_dict(), PopulationConfig.from_saved)
