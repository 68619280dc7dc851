"""The training command: every bad start is one line on stderr and exit 2, before anything is written."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agents.apps.train import build_parser, main
from agents.training import PopulationConfig, PopulationRun
from helpers import small_population_config
from ipd_zoo import FrozenMLP, Population

ROOT = Path(__file__).resolve().parents[1]
#: A run of a few seconds: 1 member, 1 iteration of 2 x 128 steps.
TINY = ["--members", "1", "--timesteps", "256", "--num-envs", "2", "--num-steps", "128", "--eval-episodes", "1",
        "--no-progress", "--ppo", '{"num_minibatches": 2, "update_epochs": 1}']


def _refused(capsys, args: list[str], message: str) -> None:
    assert main(args) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("train_population: error: "), err
    assert message in lines[0], lines[0]


def _walker_store(path: Path) -> Path:
    store = Population(path, task="Walker2d-v5", create=True)
    rng = np.random.default_rng(0)
    store.freeze(FrozenMLP([rng.normal(size=(17, 6))], [np.zeros(6)], ["tanh"]), metadata={"task": "Walker2d-v5"})
    return path


@pytest.mark.parametrize(
    "args, message",
    [
        (["--env", "Nope-v9"], "unknown environment 'Nope-v9'"),
        (["--env", "CartPole-v1"], "Box (continuous) actions"),
        (["--peers-from", "no/such/store"], "is not a population store"),
        (["--threshold", "auto"], "--threshold auto needs --peers-from"),
        (["--bound", "-1"], "bound must be a finite number > 0"),
        (["--vote-rule", "2", "--members", "2"], "--vote-rule 2 needs at least 2 peers, but member 1 has 1"),
        (["--timesteps", "100"], "less than one PPO batch"),
        (["--ppo", '{"learning_rte": 0.1}'], "unknown PPO settings learning_rte; valid keys: critic_hidden"),
    ],
)
def test_bad_settings_write_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "run"
    _refused(capsys, [*args, "--out", str(out)], message)
    assert not out.exists()


def test_peers_of_another_task_are_refused_and_the_corrected_command_works(tmp_path, capsys):
    out = tmp_path / "run"
    walkers = _walker_store(tmp_path / "walkers")
    _refused(capsys, ["--peers-from", str(walkers), "--out", str(out), *TINY], "holds a population of Walker2d-v5")
    assert not out.exists()  # no run_config.json to contradict the corrected command
    assert main(["--out", str(out), *TINY]) == 0
    assert "IPD population on Hopper-v5" in capsys.readouterr().out


def test_out_pointing_at_a_file_is_refused(tmp_path, capsys):
    target = tmp_path / "notes.txt"
    target.write_text("mine")
    _refused(capsys, ["--out", str(target)], "is a file, not a directory")
    _refused(capsys, ["--out", str(target / "run")], "is a file, not a directory")
    assert target.read_text() == "mine"


def test_other_settings_in_the_same_out_are_refused(tmp_path, capsys):
    PopulationRun(small_population_config(tmp_path / "run"), log=lambda s: None)
    _refused(capsys, ["--out", str(tmp_path / "run"), "--seed", "3"], "holds a run with other settings")


def test_ctrl_c_before_training_says_nothing_was_kept_and_how_to_resume(tmp_path, capsys, monkeypatch):
    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(PopulationRun, "__init__", interrupted)
    argv = ["--out", str(tmp_path / "run"), *TINY]
    assert main(argv) == 130
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0] == "train_population: interrupted; kept nothing: training had not started"
    assert lines[1].startswith("resume with: ") and f"--out {tmp_path / 'run'}" in lines[1] and len(lines) == 2


@pytest.mark.slow
def test_sigint_of_the_real_command_then_resume(tmp_path):
    out = tmp_path / "run"
    # Long enough (160 iterations per member) that the signal lands mid-run: the numpy
    # update finishes 4096 steps in well under a second.
    args = [sys.executable, str(ROOT / "scripts" / "train_population.py"), "--out", str(out), "--members", "2",
            "--timesteps", "40960", "--num-envs", "2", "--num-steps", "128", "--checkpoint-every", "1",
            "--eval-episodes", "1", "--no-progress", "--ppo", '{"num_minibatches": 2, "update_epochs": 1}']
    # A shell's background job inherits SIGINT ignored, and Python then never raises
    # KeyboardInterrupt: give the child the default disposition, as a terminal would.
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while not (out / "checkpoints" / "member_000.pt").exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    kept, resume = err.strip().splitlines()[-2:]
    assert kept.startswith("train_population: interrupted; kept 0 finished members") and "Traceback" not in err
    assert "member_000 at iteration " in kept and resume.startswith("resume with: python ")
    done = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "member_000: resuming at iteration" in done.stdout


def test_help_documents_every_flag_once(capsys):
    parser = build_parser()
    for action in parser._actions:
        assert action.help, action.option_strings
    with pytest.raises(SystemExit):
        main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    for flag in ("--vote-rule", "--metric", "--bound", "--start-step", "--rule", "--constraint", "--novelty-offset"):
        assert flag in text
    assert "Hopper 0.6, Walker2d 1.1, HalfCheetah 1.3, and 0.5 for other tasks" in text
    assert "(default: 128,128)" in text and "rounded down to whole PPO iterations" in text


def test_flags_reach_the_config():
    args = vars(build_parser().parse_args(
        ["--constraint", "average", "--vote-rule", "2", "--metric", "l1", "--hidden", "32,10", "--threshold", "auto"]
    ))
    config = PopulationConfig(**args)
    assert (config.rule, config.vote_rule, config.metric, config.hidden, config.threshold) == (
        "average", 2, "l1", (32, 10), "auto")
    assert build_parser().parse_args(["--vote-rule", "majority"]).vote_rule == "majority"
    assert build_parser().parse_args([]).progress is True


@pytest.mark.parametrize("args", [["--vote-rule", "some"], ["--hidden", "64,x"], ["--threshold", "high"]])
def test_unparsable_flags_exit_2(capsys, args):
    with pytest.raises(SystemExit) as info:
        build_parser().parse_args(args)
    assert info.value.code == 2
    assert "train_population: error: argument" in capsys.readouterr().err


def test_timesteps_off_the_batch_get_a_notice(tmp_path):
    logs: list[str] = []
    PopulationRun(small_population_config(tmp_path / "run", timesteps=2500), log=logs.append)  # batch 1024
    assert logs == ["note: --timesteps 2500 is rounded down to 2 whole iterations of 1024 steps "
                    "(--num-envs x --num-steps): 2048 steps per member"]


def test_the_run_builds_its_env_from_the_settings(tmp_path):
    run = PopulationRun(small_population_config(tmp_path / "run", rule="average", metric="l1", threshold=0.8),
                        log=lambda s: None)
    envs = run.make_envs([])
    try:
        spec = envs.constraint_spec
        assert (spec.rule, spec.metric, spec.threshold, spec.enforce) == ("average", "l1", 0.8, True)
    finally:
        envs.close()
