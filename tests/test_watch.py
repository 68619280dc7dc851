"""``scripts/watch.py`` and :mod:`agents.reporting.rendering`: videos and motion strips rendered
off-screen from a small store of untrained policies, and one-line errors for bad input."""

from __future__ import annotations

import ctypes.util
import errno
import io
import os
import re
import subprocess
import sys
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest

from agents.reporting import rendering
from ipd_zoo import FrozenMLP, Population
from helpers import needs_gl

ROOT = Path(__file__).resolve().parents[1]
TASK = "Hopper-v5"
OBS, ACT = 11, 3
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _still() -> FrozenMLP:
    """A policy that always answers the zero action (Hopper stands for over 100 steps)."""
    return FrozenMLP((np.zeros((OBS, ACT)),), (np.zeros(ACT),), ("tanh",))




@pytest.fixture
def store(tmp_path, make_mlp) -> Population:
    """Three members: two identical still policies (distance 0) and a random one."""
    pop = Population(tmp_path / "run" / "population", task=TASK, create=True)
    pop.freeze(_still(), metadata={"threshold": 0.6})
    pop.freeze(_still(), metadata={"threshold": 0.6})
    pop.freeze(make_mlp(3, OBS, ACT, hidden=(16,)), metadata={"threshold": 0.6})
    return pop


def _watch(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "watch.py"), *args],
        capture_output=True, text=True, timeout=300, env={**os.environ, **(env or {})},
    )


def _one_line_error(done: subprocess.CompletedProcess, *fragments: str) -> None:
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


@pytest.mark.slow  # ~15 s: two subprocess start-ups and 60 rendered frames
@needs_gl
def test_watch_writes_a_video_and_a_strip(store):
    out = store.path.parent / "watch"
    done = _watch(str(store.path), "--member", "0", "--member", "2", "--max-steps", "30", "--peers", "others")
    assert done.returncode == 0, done.stderr
    # member 0 has an identical twin among its peers: d = 0 < r0, the cumulative rule fires at tS.
    first = next(line for line in done.stdout.splitlines() if line.startswith("member_000: "))
    assert "would fire at step 20" in first
    # The member's gait from the simulator, printed under its line (a still policy: no stride).
    gait = next(line for line in done.stdout.splitlines() if line.startswith("member_000 gait: "))
    assert re.fullmatch(r"member_000 gait: contact foot_geom [01]\.\d\d; torso height \d\.\d\d m, pitch [+-]\d\.\d\d rad; "
                        r"forward velocity [+-]\d\.\d\d m/s; stride (\d+\.\d\d|nan) Hz", gait), gait
    video = out / "member_000.mp4"
    reader = imageio.get_reader(video, format="FFMPEG")
    frames = [frame for frame in reader]
    reader.close()
    assert len(frames) == 31  # s_0 .. s_30
    assert frames[0].shape == (240, 320, 3) and frames[0].std() > 5  # a picture, not a blank
    strip = (out / "motion_strip.png").read_bytes()
    assert strip[:8] == PNG_SIGNATURE
    image = imageio.imread(io.BytesIO(strip))
    assert image.ndim == 3 and image.shape[0] > 2 * 240 and image.shape[1] >= 640  # two rows of 240-px frames
    assert not (out / "member_001.mp4").exists()


@needs_gl
def test_the_w2_and_state_metrics_are_measured_as_the_envs_measure_them():
    """ipd-watch's constraint goes through the envs' pipeline for the newer metrics too: W2 sees
    the stds (a twin fires at tS, a peer that differs only in its std sits ||sigma - sigma_j||
    away), the state metric sees where the learner goes (its own states: 0, fires at tS)."""
    import dataclasses

    import gymnasium as gym

    from ipd_zoo import StateSample

    still = dataclasses.replace(_still(), action_std=np.full(ACT, 0.5))
    wider = dataclasses.replace(_still(), action_std=np.full(ACT, 0.8))
    twin = rendering.record_episode(still, TASK, max_steps=24, every=24, peers=[still], threshold=0.1,
                                    width=64, height=48, constraint={"metric": "w2"})
    assert twin.fired_step == 20 and np.all(twin.uniqueness == 0.0)
    apart = rendering.record_episode(still, TASK, max_steps=24, every=24, peers=[wider], threshold=0.1,
                                     width=64, height=48, constraint={"metric": "w2"})
    assert apart.fired_step is None
    np.testing.assert_allclose(apart.uniqueness, np.sqrt(ACT * 0.3**2), rtol=1e-12)
    # the states the still policy visits from the same reset, recorded as a peer's sample
    sim = gym.make(TASK)
    obs, _ = sim.reset(seed=0)
    visited = [obs]
    for _ in range(30):
        obs, *_ = sim.step(np.zeros(ACT))
        visited.append(obs)
    sim.close()
    sample = StateSample(np.array(visited), np.arange(len(visited)))
    replay = rendering.record_episode(still, TASK, max_steps=24, every=24, peers=[dataclasses.replace(_still(), states=sample)],
                                      threshold=0.1, width=64, height=48, constraint={"metric": "state"})
    assert replay.fired_step == 20 and np.all(replay.uniqueness == 0.0)


@needs_gl
def test_episode_frames_positions_and_gif(store, tmp_path):
    policy = store[0].policy
    twin = store[1].policy
    episode = rendering.record_episode(policy, TASK, max_steps=24, every=4, peers=[twin], threshold=0.6,
                                       width=64, height=48)
    assert list(episode.steps) == [0, 4, 8, 12, 16, 20, 24] and episode.length == 24
    assert episode.frames.shape == (7, 48, 64, 3) and episode.frames.dtype == np.uint8
    assert episode.fired_step == 20 and episode.fired_x == pytest.approx(episode.x[5], abs=1e-9)
    assert np.all(episode.uniqueness == 0.0)
    # The average rule fires only after tS: one step later.
    average = rendering.record_episode(policy, TASK, max_steps=24, every=24, peers=[twin], threshold=0.6,
                                       width=64, height=48, constraint={"rule": "average"})
    assert average.fired_step == 21
    gif = rendering.write_video(episode.frames, tmp_path / "m.gif", fps=episode.fps)
    assert len(imageio.mimread(gif)) == 7
    alone = rendering.record_episode(policy, TASK, max_steps=5, width=64, height=48)
    assert alone.fired_step is None and alone.uniqueness is None
    strip = rendering.motion_strip([episode, alone], tmp_path / "strip.png", labels=["a", "b"], snapshots=3)
    assert strip.read_bytes()[:8] == PNG_SIGNATURE
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp-")]  # atomic writes left nothing


@needs_gl
def test_a_member_without_a_record_falls_back_to_the_earlier_members_and_says_so(store, capsys):
    from agents.apps.watch import main

    main([str(store.path), "--member", "1", "--max-steps", "4", "--width", "64", "--height", "48",
          "--snapshots", "2"])
    out = capsys.readouterr().out
    assert "member_001: no trained_against record (frozen by an older version): measured against the members " \
           "before it" in out
    assert "(r0 = 0.6, 1 peer)" in out


def test_missing_store_is_one_line_and_creates_nothing(tmp_path):
    missing = tmp_path / "runs" / "typo" / "population"
    _one_line_error(_watch(str(missing)), "no population store at", str(missing))
    assert not (tmp_path / "runs").exists()


def test_run_directory_gets_a_hint(store):
    run = store.path.parent
    _one_line_error(_watch(str(run)), f"did you mean {store.path}")
    assert not (run / "watch").exists()


def test_unknown_member(store, capsys):
    _one_line_error(_watch(str(store.path), "--member", "7"), "no member '7'", "member_002")
    _in_process_error(capsys, [str(store.path), "--member", "nobody"], "no member 'nobody'")
    assert not (store.path.parent / "watch").exists()


def _in_process_error(capsys, argv: list[str], fragment: str) -> None:
    """The same command line through ``main`` in this process (no interpreter start-up)."""
    from agents.apps.watch import main

    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_info.value.code == 2 and len(err) == 1 and fragment in err[0], err


@pytest.mark.parametrize(
    "flags, fragment",
    [(["--width", "17"], "--width"), (["--max-steps", "0"], "--max-steps"), (["--format", "avi"], "--format"),
     (["--peers", "/no/such/store"], "--peers: no population store at /no/such/store")],
)
def test_bad_flags_are_one_line(store, capsys, flags, fragment):
    _in_process_error(capsys, [str(store.path), *flags], fragment)
    assert not (store.path.parent / "watch").exists()


def test_missing_gl_library_is_one_line(store):
    absent = [b for b, lib in (("osmesa", "OSMesa"), ("egl", "EGL")) if not ctypes.util.find_library(lib)]
    if not absent:
        pytest.skip("both EGL and OSMesa are installed: no missing library to name")
    backend = absent[0]
    done = _watch(str(store.path), env={"MUJOCO_GL": backend})
    _one_line_error(done, f"MUJOCO_GL={backend}", "apt-get install")
    assert not (store.path.parent / "watch").exists()


def test_every_flag_has_help():
    from agents.apps.watch import build_parser

    for action in build_parser()._actions:
        assert action.help, action.option_strings or action.dest


def _synthetic(x: np.ndarray) -> rendering.Episode:
    frames = np.random.default_rng(0).integers(0, 255, size=(len(x), 24, 32, 3), dtype=np.uint8)
    return rendering.Episode(frames=frames, steps=np.arange(len(x)), x=x, episode_return=0.0, length=len(x) - 1,
                             terminated=False, fired_step=None, fired_x=None, uniqueness=None, fps=30.0)


def test_strip_snapshots_follow_the_distance(tmp_path):
    runner = _synthetic(np.linspace(0.0, 10.0, 101))
    stander = _synthetic(np.full(101, 5.0))
    picks = rendering._snapshot_picks(runner, count=6, gap=1.5)
    assert picks[0] == 0 and len(picks) <= 6 and np.all(np.diff(runner.x[picks]) >= 2.0 - 1e-9)  # 10 m / 5 gaps
    # Standing still (or travelling under a metre): the snapshots are spaced in time, not one picture.
    assert rendering.spaced_in_time(stander) and not rendering.spaced_in_time(runner)
    assert list(rendering._snapshot_picks(stander, count=6, gap=1.5)) == [0, 20, 40, 60, 80, 100]
    shuffler = _synthetic(np.linspace(5.0, 5.9, 101))
    assert rendering.spaced_in_time(shuffler) and len(rendering._snapshot_picks(shuffler, count=6, gap=0.2)) == 6
    row = rendering._strip_row(stander, np.array([0, 50, 100]), crop=16, left=0.0, scale=30.0, width=400)
    assert np.array_equal(row[:, :16], stander.frames[0, :, 8:24])  # first snapshot at the left edge,
    assert np.array_equal(row[:, 384:], stander.frames[100, :, 8:24])  # the last at the right: spread in time
    assert len(rendering._snapshot_picks(runner, count=4, gap=None)) == 4  # no scale: evenly in time
    out = rendering.motion_strip([runner, stander], tmp_path / "s.png", snapshots=6, crop=16, max_width=400)
    image = imageio.imread(out)
    assert image.shape[1] >= 400 and image[..., :3].std() > 0


# ---------------------------------------------------------------------------------------- outputs, GL, odd stores
from cli_helpers import assert_one_line_error, interrupt_when, leftovers  # noqa: E402


def test_out_that_is_a_file_fails_before_filming(store, tmp_path):
    target = tmp_path / "taken"
    target.write_text("keep me")
    done = _watch(str(store.path), "--out", str(target))
    assert_one_line_error(done, f"--out {target} is a file, not a folder")
    assert target.read_text() == "keep me" and "filming" not in done.stdout


def test_out_where_nothing_can_be_written(store):
    done = _watch(str(store.path), "--out", "/sys/ipd-watch-out")  # sysfs refuses new files, even to root
    assert_one_line_error(done, "--out /sys/ipd-watch-out", "cannot write in /sys")
    assert "filming" not in done.stdout


def test_glfw_without_a_display_is_one_line(store):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "watch.py"), str(store.path)],
                          capture_output=True, text=True, timeout=300, env={**env, "MUJOCO_GL": "glfw"})
    assert_one_line_error(done, "MUJOCO_GL=glfw needs a display", "MUJOCO_GL=egl")
    assert not (store.path.parent / "watch").exists()


def test_recorded_threshold_that_is_not_a_number(tmp_path):
    pop = Population(tmp_path / "population", task=TASK, create=True)
    pop.freeze(_still(), metadata={"threshold": "abc"})
    done = _watch(str(pop.path))
    assert_one_line_error(done, "member_000", "threshold 'abc'", "--threshold")
    assert not (tmp_path / "watch").exists()


def test_members_that_do_not_fit_the_task(tmp_path, make_mlp):
    pop = Population(tmp_path / "population", task=TASK, create=True)
    pop.freeze(make_mlp(0, 17, 6, hidden=(8,)))  # Walker2d-sized weights in a Hopper store
    done = _watch(str(pop.path))
    assert_one_line_error(done, "member_000", "obs_dim=17", "act_dim=6", "Hopper-v5 has obs_dim=11, act_dim=3")
    assert not (tmp_path / "watch").exists()


@needs_gl
def test_task_drawn_with_a_missing_package(tmp_path):
    pytest.importorskip("matplotlib")
    try:
        import pygame  # noqa: F401
        pytest.skip("pygame is installed: nothing missing to name")
    except ImportError:
        pass
    pop = Population(tmp_path / "population", task="Pendulum-v1", create=True)
    pop.freeze(FrozenMLP((np.zeros((3, 1)),), (np.zeros(1),), ("tanh",)))
    done = _watch(str(pop.path), "--max-steps", "3")
    assert_one_line_error(done, "member_000", "Pendulum-v1", "pygame", "pip install")
    assert not (tmp_path / "watch" / "member_000.mp4").exists()


@pytest.mark.slow  # ~10 s: renders until interrupted
@needs_gl
def test_ctrl_c_is_one_line_and_leaves_no_half_file(store):
    argv = [sys.executable, str(ROOT / "scripts" / "watch.py"), str(store.path), "--max-steps", "1000"]
    done = interrupt_when(argv, "filming 3 members")
    assert_one_line_error(done, "ipd-watch: interrupted", status=130)
    assert not leftovers(store.path.parent / "watch")


@needs_gl
def test_a_full_disk_is_one_line(store, monkeypatch, capsys):
    from agents.apps.watch import main

    def full(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device", str(dst))

    monkeypatch.setattr(os, "replace", full)  # every atomic write ends in os.replace
    with pytest.raises(SystemExit) as exit_info:
        main([str(store.path), "--member", "0", "--max-steps", "3", "--format", "gif"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_info.value.code == 2 and len(err) == 1, err
    assert "member_000.gif: no space left on the device" in err[0]
    assert not leftovers(store.path.parent / "watch") and not (store.path.parent / "watch" / "member_000.gif").exists()
