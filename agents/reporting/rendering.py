"""Off-screen rendering of policies on a task: episode frames, videos and motion strips.

One module for every picture of a policy in motion: ``scripts/watch.py`` uses it to film the
members of a population, and a report can use :func:`motion_strip` for figures in the style
of the paper's Fig. 2 (snapshots of one episode laid out by the distance travelled).

* :func:`record_episode` runs a deterministic batch policy ``(B, obs_dim) -> (B, act_dim)``
  for one episode with ``gymnasium.make(task, render_mode="rgb_array")`` and returns an
  :class:`Episode`: frames, the x position of every step and, given peers, the step at which
  the uniqueness constraint would have ended the episode (the episode itself runs on).
* :func:`write_video` writes frames as MP4 (``imageio-ffmpeg``) or GIF (Pillow).
* :func:`motion_strip` draws one row per episode and saves a PNG.

MuJoCo renders through EGL or OSMesa when there is no display. Unless ``MUJOCO_GL`` is set
already, this module picks the first of the two whose library is installed, before any
renderer is made; :func:`check_gl` turns a missing library into a one-line
:class:`RenderError` naming the library and the package that provides it.
"""

from __future__ import annotations

import ctypes.util
import io
import math
import os
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

__all__ = [
    "Episode",
    "RenderError",
    "check_gl",
    "gl_backend",
    "record_episode",
    "task_dims",
    "write_video",
    "motion_strip",
    "VIDEO_FORMATS",
    "MIN_TRAVEL",
    "spaced_in_time",
]

#: ``MUJOCO_GL`` value -> (library name for ``ctypes.util.find_library``, how to install it)
_GL_LIBRARIES = {
    "egl": ("EGL", "apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri"),
    "osmesa": ("OSMesa", "apt-get install -y libosmesa6"),
}
VIDEO_FORMATS = ("mp4", "gif")
#: A strip row whose episode travels less than this (metres) spaces its snapshots in time: placed
#: by distance they would all land on one spot and show a single picture.
MIN_TRAVEL = 1.0

Policy = Callable[[np.ndarray], np.ndarray]


def _pick_gl() -> str:
    """The first off-screen backend whose library is installed (``egl`` when neither is)."""
    for backend, (library, _) in _GL_LIBRARIES.items():
        if ctypes.util.find_library(library):
            return backend
    return "egl"


# Gymnasium reads MUJOCO_GL when it makes a renderer, so setting it here (at import, before
# any renderer exists) is enough; a value the user chose is left alone.
if not os.environ.get("MUJOCO_GL"):
    os.environ["MUJOCO_GL"] = _pick_gl()


class RenderError(RuntimeError):
    """Rendering cannot work here (missing GL library, unknown task, no video writer)."""


def gl_backend() -> str:
    """The off-screen backend MuJoCo will use (the value of ``MUJOCO_GL``)."""
    return os.environ.get("MUJOCO_GL", "").strip().lower()


_GL_CHECKED: set[str] = set()  # backends that made a context once in this process


def check_gl() -> str:
    """Make sure an off-screen GL context can be created; return the backend's name.

    :raises RenderError: the backend's library is missing or a context cannot be made; the
        message names the library and how to install it (or the other backend to try).
    """
    backend = gl_backend()
    if backend in _GL_CHECKED:
        return backend
    if backend not in _GL_LIBRARIES:
        if backend == "glfw":
            # A window system: it needs a display (without one MuJoCo dies with a FatalError).
            if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
                raise RenderError(
                    "MUJOCO_GL=glfw needs a display, and DISPLAY is not set: unset MUJOCO_GL "
                    "(off-screen rendering is picked by itself) or use MUJOCO_GL=egl or MUJOCO_GL=osmesa"
                )
            return backend
        raise RenderError(f"MUJOCO_GL={backend!r} is not an off-screen backend; use MUJOCO_GL=egl or MUJOCO_GL=osmesa")
    library, fix = _GL_LIBRARIES[backend]
    other = "osmesa" if backend == "egl" else "egl"
    if not ctypes.util.find_library(library):
        raise RenderError(
            f"off-screen rendering with MUJOCO_GL={backend} needs lib{library}, which is not installed: "
            f"run `{fix}` (or `bash scripts/setup.sh` as root), or try MUJOCO_GL={other}"
        )
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        else:
            from mujoco.osmesa import GLContext
        context = GLContext(16, 16)
        context.free()
        _GL_CHECKED.add(backend)
    except Exception as exc:  # noqa: BLE001 - PyOpenGL fails in many shapes; all mean the same
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RenderError(
            f"cannot create an off-screen GL context with MUJOCO_GL={backend} ({detail}): "
            f"run `{fix}`, or try MUJOCO_GL={other}"
        ) from None
    return backend


@dataclass
class Episode:
    """One rendered episode.

    ``frames[t]`` and ``x[t]`` show the state ``s_t`` (``t = 0`` right after reset), so there are
    ``length + 1`` of each when every step is kept (``every=1``); ``steps[i]`` is the step
    index of ``frames[i]``.
    """

    frames: np.ndarray  #: ``(N, H, W, 3)`` uint8
    steps: np.ndarray  #: ``(N,)`` int, the step each frame shows
    x: np.ndarray | None  #: ``(N,)`` x position of the body at each frame (None: the task has none)
    episode_return: float  #: undiscounted task return
    length: int  #: steps taken
    terminated: bool  #: the task ended the episode (a fall), not its time limit
    fired_step: int | None  #: first step ``t`` at which the constraint would have fired (None: never)
    fired_x: float | None  #: the x position at ``fired_step``
    uniqueness: np.ndarray | None  #: ``(length,)`` the running uniqueness ``U_t`` (None without peers)
    fps: float  #: playback rate at which the video runs in real time
    px_per_metre: float | None = None  #: the camera's scale at the body (None: not a MuJoCo camera)
    body_width: float | None = None  #: the body's typical (median) extent along x, in metres (None: unknown)


def _make_task(task: str, width: int, height: int) -> Any:
    import gymnasium as gym

    from ipd_zoo.tasks import reraise_interrupt

    try:
        return gym.make(task, render_mode="rgb_array", width=width, height=height)
    except TypeError:  # a task whose constructor has no width/height
        try:
            return gym.make(task, render_mode="rgb_array")
        except gym.error.Error as exc:
            reraise_interrupt(exc)
            raise RenderError(f"cannot make task {task!r}: {exc}") from None
    except gym.error.Error as exc:
        reraise_interrupt(exc)
        raise RenderError(f"cannot make task {task!r}: {exc}") from None


def task_dims(task: str) -> tuple[int, int]:
    """``(obs_dim, act_dim)`` of a Gymnasium task, as a policy for it takes and gives them.

    :param task: a Gymnasium id.
    :returns: the flat observation size and the action size (``n`` of a ``Discrete`` action).
    :raises RenderError: the task cannot be made.
    """
    import gymnasium as gym

    from ipd_zoo.tasks import reraise_interrupt

    try:
        env = gym.make(task)
    except gym.error.Error as exc:
        reraise_interrupt(exc)
        raise RenderError(f"cannot make task {task!r}: {exc}") from None
    try:
        act = env.action_space
        act_dim = int(act.n) if isinstance(act, gym.spaces.Discrete) else int(np.prod(act.shape))
        return int(np.prod(env.observation_space.shape)), act_dim
    finally:
        env.close()


def _x_position(env: Any) -> float | None:
    """The root body's x coordinate of a MuJoCo locomotion task (``qpos[0]``), else None."""
    data = getattr(env.unwrapped, "data", None)
    qpos = getattr(data, "qpos", None)
    if qpos is None or len(qpos) == 0:
        return None
    return float(qpos[0])


def _offscreen_viewer(env: Any) -> Any:
    """Gymnasium's off-screen MuJoCo viewer of ``env`` (made now if need be), or None."""
    renderer = getattr(env.unwrapped, "mujoco_renderer", None)
    if renderer is None:
        return None
    return renderer._get_viewer("rgb_array")  # gymnasium makes it lazily; we need its scene and camera


def _plain_rendering(viewer: Any) -> None:
    """Switch off shadows and reflections: with software GL they cost 5x the rest of a frame."""
    import mujoco

    for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
        viewer.scn.flags[flag] = 0


def _camera_scale(env: Any, viewer: Any, height: int) -> float | None:
    """Pixels per metre at the point the camera looks at: ``height`` over the visible height."""
    model = getattr(env.unwrapped, "model", None)
    if viewer is None or model is None or viewer.cam.distance <= 0:
        return None
    visible = 2.0 * float(viewer.cam.distance) * math.tan(math.radians(float(model.vis.global_.fovy)) / 2)
    return height / visible if visible > 0 else None


def _body_width(env: Any) -> float | None:
    """Extent along x of every geom not fixed to the world (the floor is), in metres.

    Capsules and cylinders (the limbs of the locomotion tasks) count by their end points and
    radius; other shapes by their bounding sphere.
    """
    model, data = getattr(env.unwrapped, "model", None), getattr(env.unwrapped, "data", None)
    if model is None or data is None:
        return None
    import mujoco

    moving = np.flatnonzero(np.asarray(model.geom_bodyid) != 0)
    if not len(moving):
        return None
    centre = np.asarray(data.geom_xpos)[moving, 0]
    reach = np.asarray(model.geom_rbound)[moving].copy()
    limb = np.isin(np.asarray(model.geom_type)[moving], (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER))
    size = np.asarray(model.geom_size)[moving]
    axis_x = np.asarray(data.geom_xmat)[moving].reshape(-1, 3, 3)[:, 0, 2]  # x part of each geom's own z axis
    reach[limb] = np.abs(axis_x[limb]) * size[limb, 1] + size[limb, 0]
    return float((centre + reach).max() - (centre - reach).min())


def _follow(env: Any, viewer: Any) -> None:
    """Point the camera at the root body's x, so the body stays in the middle of every frame.

    Gymnasium renders with a free camera whose ``lookat`` stays where the task put it (some
    tasks' bodies run out of the picture); moving ``lookat`` along x keeps the view's height
    and angle.
    """
    data = getattr(env.unwrapped, "data", None)
    if viewer is None or data is None or len(data.xpos) < 2:
        return
    viewer.cam.lookat[0] = float(data.xpos[1][0])  # body 0 is the world; body 1 the root of the model


class _ConstraintWatch:
    """The learner's constraint against frozen peers, measured but never enforced: the envs'
    own :class:`~ipd_zoo.envs.pipeline.StepPipeline` for one episode, so the same distances
    (the spec's metric, total variation on Discrete tasks) and the same rule."""

    def __init__(self, peers: Sequence[Policy], threshold: float, action_space: Any, obs_dim: int,
                 learner: Policy | None = None, **settings: Any):
        from gymnasium import spaces

        from ipd_zoo import ConstraintSpec
        from ipd_zoo.core.gaussian import std_of
        from ipd_zoo.envs.pipeline import StepPipeline

        spec = ConstraintSpec(threshold=threshold, **settings)
        peers = list(peers)
        if isinstance(action_space, spaces.Discrete):  # these peers give action probabilities
            peers = [p if hasattr(p, "action_probabilities") else _Probabilities(p) for p in peers]
        self.pipeline = StepPipeline(peers, spec, obs_dim=obs_dim, action_space=action_space)
        self.metric = self.pipeline.metric
        #: with w2 the learner's Gaussian is compared: its mean ``mu`` and this std
        self._std = std_of(learner, "the watched policy", self.pipeline.act_dim) if self.pipeline.gaussian else None
        self.pipeline.reset()

    def step(self, obs: np.ndarray, mu: np.ndarray) -> tuple[bool, float]:
        """Account for the learner's deterministic action ``mu`` on ``obs``: (fired, U_t)."""
        if self._std is not None:
            mu = np.concatenate([mu, self._std])
        decided = self.pipeline.step(obs[None, :], mu[None, :])
        return bool(decided.violated[0]), float(decided.uniqueness[0])


class _Probabilities:
    """A callable peer of a Discrete task (``obs -> action probabilities``) as the envs take it."""

    def __init__(self, peer: Policy):
        self.action_probabilities = peer


def record_episode(
    policy: Policy,
    task: str,
    *,
    seed: int = 0,
    max_steps: int | None = None,
    width: int = 320,
    height: int = 240,
    every: int = 1,
    peers: Sequence[Policy] = (),
    threshold: float | None = None,
    constraint: dict[str, Any] | None = None,
    shadows: bool = False,
    follow: bool = True,
) -> Episode:
    """Run ``policy`` deterministically for one episode of ``task`` and film it off-screen.

    :param policy: maps a batch of raw observations ``(B, obs_dim)`` to actions ``(B, act_dim)``
        (a :class:`~ipd_zoo.FrozenMLP`, a population member's ``policy``, any callable).
    :param task: a Gymnasium id with an ``rgb_array`` render mode, e.g. ``"Hopper-v5"``.
    :param seed: seed of the task's reset.
    :param max_steps: stop after this many steps (default: the task's own time limit).
    :param width: frame width in pixels.
    :param height: frame height in pixels.
    :param every: keep every ``every``-th frame (the first and last are always kept).
    :param peers: frozen peers to measure the policy against; the episode is not cut short,
        :attr:`Episode.fired_step` says where the constraint would have ended it.
    :param threshold: ``r0`` of that constraint (required with peers).
    :param constraint: further :class:`~ipd_zoo.ConstraintSpec` settings,
        e.g. ``{"rule": "average", "start_step": 20}``.
    :param shadows: render shadows and reflections (slow with software GL).
    :param follow: keep the camera on the body as it moves (off: the task's own camera).
    :raises RenderError: no off-screen GL, or the task cannot be made.
    :raises ValueError: a bad argument, or peers without a threshold.
    """
    _check_recording(width, height, every, max_steps, peers, threshold)
    check_gl()
    env = _make_task(task, width, height)
    import gymnasium as gym
    import mujoco

    try:
        discrete = isinstance(env.action_space, gym.spaces.Discrete)
        watch = None
        if peers:
            obs_dim = int(np.prod(env.observation_space.shape))
            watch = _ConstraintWatch(peers, threshold, env.action_space, obs_dim, policy, **(constraint or {}))
        camera = _Camera(env, follow=follow, shadows=shadows)
        return _film(env, camera, policy, watch, task=task, seed=seed, max_steps=max_steps, every=every,
                     height=height, discrete=discrete)
    except gym.error.DependencyNotInstalled as exc:  # e.g. the classic-control tasks draw with pygame
        raise RenderError(f"rendering {task} needs a package that is not installed: {exc}") from None
    except mujoco.FatalError as exc:  # MuJoCo could not make its GL context
        raise RenderError(f"MuJoCo cannot render {task} with MUJOCO_GL={gl_backend()} ({exc}); "
                          "try MUJOCO_GL=egl or MUJOCO_GL=osmesa") from None
    finally:
        env.close()


def _check_recording(width: int, height: int, every: int, max_steps: int | None, peers: Sequence[Policy],
                     threshold: float | None) -> None:
    if width < 16 or height < 16 or width % 2 or height % 2:
        raise ValueError(f"width and height must be even and at least 16, got {width}x{height}")
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    if peers and threshold is None:
        raise ValueError("peers were given without a threshold r0")


class _Camera:
    """The task's off-screen viewer: plain lighting unless shadows are asked for, following the body."""

    def __init__(self, env: Any, *, follow: bool, shadows: bool):
        self.env, self.follow = env, follow
        self.viewer = _offscreen_viewer(env)
        if self.viewer is not None and not shadows:
            _plain_rendering(self.viewer)

    def frame(self) -> Any:
        if self.follow:
            _follow(self.env, self.viewer)
        return self.env.render()


def _act(policy: Policy, obs: Any, discrete: bool, low: Any, high: Any) -> tuple[np.ndarray, Any]:
    """The policy's deterministic output on ``obs`` and the action the task takes from it."""
    mu = np.asarray(policy(np.asarray(obs, dtype=np.float64)[None, :]), dtype=np.float64)[0]
    if discrete:  # the policy gives action probabilities: take the likeliest action
        return mu, int(np.argmax(mu))
    return mu, (np.clip(mu, low, high) if low is not None else mu)


def _film(env: Any, camera: _Camera, policy: Policy, watch: Any, *, task: str, seed: int, max_steps: int | None,
          every: int, height: int, discrete: bool) -> Episode:
    """One deterministic episode, every ``every``-th frame kept (and the first and last)."""
    low, high = getattr(env.action_space, "low", None), getattr(env.action_space, "high", None)
    fps = float(env.metadata.get("render_fps") or 30)
    obs, _ = env.reset(seed=seed)
    first = camera.frame()
    scale = _camera_scale(env, camera.viewer, height)
    if not isinstance(first, np.ndarray) or first.ndim != 3:
        raise RenderError(f"task {task!r} does not render rgb_array frames (render() gave {type(first).__name__})")
    frames, steps, xs, widths, uniq = [first], [0], [_x_position(env)], [_body_width(env)], []
    total, t, terminated, fired_step, fired_x = 0.0, 0, False, None, None
    while True:
        mu, action = _act(policy, obs, discrete, low, high)
        if watch is not None:
            fired, u = watch.step(np.asarray(obs, dtype=np.float64), mu)
            uniq.append(u)
            if fired and fired_step is None:
                fired_step, fired_x = t, _x_position(env)
        obs, reward, terminated, truncated, _ = env.step(action)
        total, t = total + float(reward), t + 1
        done = terminated or truncated or (max_steps is not None and t >= max_steps)
        if t % every == 0 or done:
            frames.append(camera.frame())
            steps.append(t)
            xs.append(_x_position(env))
            widths.append(_body_width(env))
        if done:
            break
    return Episode(
        frames=np.stack(frames).astype(np.uint8, copy=False),
        steps=np.asarray(steps, dtype=np.int64),
        x=np.asarray(xs, dtype=np.float64) if all(x is not None for x in xs) else None,
        episode_return=total,
        length=t,
        terminated=bool(terminated),
        fired_step=fired_step,
        fired_x=fired_x,
        uniqueness=np.asarray(uniq) if watch is not None else None,
        fps=fps / every,
        px_per_metre=scale,
        body_width=float(np.median(widths)) if all(w is not None for w in widths) else None,
    )


def _replace_atomically(path: Path, write: Callable[[Path], None]) -> None:
    """``write`` a temporary file next to ``path``, then move it into place."""
    from ipd_zoo.fileio.atomic import TMP_PREFIX, fsync_dir

    tmp = path.parent / f"{TMP_PREFIX}{uuid.uuid4().hex[:12]}-{path.name}"
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def write_video(frames: np.ndarray, path: str | os.PathLike, fps: float = 30.0) -> Path:
    """Write frames as a video; the format follows the suffix (``.mp4`` or ``.gif``).

    :param frames: ``(N, H, W, 3)`` uint8 frames (H and W even for MP4).
    :param path: where to write; the file is replaced atomically.
    :param fps: playback rate (GIFs store whole milliseconds per frame, so it is approximate).
    :returns: the path written.
    :raises RenderError: MP4 was asked for and ``imageio-ffmpeg`` is not installed.
    :raises ValueError: an unknown suffix or badly shaped frames.
    """
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in VIDEO_FORMATS:
        raise ValueError(f"video format {path.suffix!r} is not supported; use one of {VIDEO_FORMATS}")
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) == 0:
        raise ValueError(f"frames must be (N, H, W, 3) with N >= 1, got {frames.shape}")
    import imageio.v2 as imageio

    if fmt == "mp4":
        try:
            import imageio_ffmpeg  # noqa: F401 - the writer imageio uses for MP4
        except ImportError:
            raise RenderError(
                "writing MP4 needs imageio-ffmpeg: pip install 'ipd-zoo[render]' (or write a .gif)"
            ) from None

        def write(tmp: Path) -> None:
            # macro_block_size=2: keep the frame size as it is (libx264 only needs even sizes).
            with imageio.get_writer(tmp, format="FFMPEG", fps=fps, macro_block_size=2, codec="libx264",
                                    pixelformat="yuv420p", output_params=["-loglevel", "error"]) as writer:
                for frame in frames:
                    writer.append_data(frame)
    else:

        def write(tmp: Path) -> None:
            duration_ms = max(20, int(round(1000.0 / fps)))  # most viewers ignore shorter delays
            imageio.mimwrite(tmp, list(frames), format="GIF", duration=duration_ms, loop=0)

    path.parent.mkdir(parents=True, exist_ok=True)
    _replace_atomically(path, write)
    return path


def spaced_in_time(episode: Episode, min_travel: float = MIN_TRAVEL) -> bool:
    """Whether a strip row of ``episode`` spaces its snapshots in time rather than by distance:
    it has no x positions, or its body travels less than ``min_travel`` metres.

    :param episode: a recorded episode.
    :param min_travel: metres from the start to the furthest point reached.
    """
    if episode.x is None:
        return True
    return float(np.abs(episode.x - episode.x[0]).max()) < min_travel


def _snapshot_picks(episode: Episode, count: int, gap: float | None) -> np.ndarray:
    """Frames for a strip row: ``count`` evenly in time, or, with positions, one whenever the body
    has moved ``gap`` metres from the last one kept (so snapshots do not cover each other)."""
    last = len(episode.frames) - 1
    if gap is None or spaced_in_time(episode):
        return np.unique(np.linspace(0, last, count).round().astype(int))
    span = float(episode.x.max() - episode.x.min())
    gap = max(gap, span / max(1, count - 1))  # at most ``count`` snapshots
    picks = [0]
    for i in range(1, last + 1):
        if abs(episode.x[i] - episode.x[picks[-1]]) >= gap * (1 - 1e-9):
            picks.append(i)
    return np.asarray(picks)


def _strip_row(episode: Episode, picks: np.ndarray, crop: int, left: float, scale: float | None,
               width: int) -> np.ndarray:
    """One row: the picked snapshots pasted at their x position (or evenly, without positions)."""
    frames = episode.frames
    height, frame_w = frames.shape[1:3]
    crop = min(crop, frame_w)
    c0 = (frame_w - crop) // 2  # the camera follows the body: it is in the middle of each frame
    row = np.full((height, width, 3), 255, dtype=np.uint8)
    for n, i in enumerate(picks):
        if scale is not None and not spaced_in_time(episode):
            at = int(round((episode.x[i] - left) * scale))
        else:
            at = int(round(n * (width - crop) / max(1, len(picks) - 1)))
        at = min(max(at, 0), width - crop)
        row[:, at : at + crop] = frames[i, :, c0 : c0 + crop]
    return row


def _default_crop(episodes: Sequence[Episode], frame_w: int) -> int:
    """Snapshot width: the body's typical extent plus a margin, at the camera's scale (else half a
    frame). Typical, not widest: one fall would otherwise widen every snapshot of the strip."""
    widths = [e.body_width for e in episodes]
    scales = [e.px_per_metre for e in episodes]
    if any(w is None for w in widths) or any(not s for s in scales):
        return frame_w // 2
    return int(min(frame_w, max(16, math.ceil((max(widths) + 0.3) * min(scales)))))


def motion_strip(
    episodes: Sequence[Episode],
    path: str | os.PathLike,
    *,
    labels: Sequence[str] | None = None,
    snapshots: int = 10,
    crop: int | None = None,
    max_width: int = 2400,
    title: str | None = None,
) -> Path:
    """Save a motion strip: one row per episode, snapshots placed by the distance travelled.

    All rows share one horizontal scale (pixels per metre), so a member that went further
    reaches further right. A snapshot is taken each time the body has moved on by one
    snapshot's width (at most ``snapshots`` per row), so snapshots never hide each other. A row
    whose episode travels less than :data:`MIN_TRAVEL` (or has no x position) has its
    ``snapshots`` spaced evenly in time across the row instead, and says so in its title. A red
    line marks where the constraint would have fired.

    :param episodes: the episodes, one row each (frames of equal height).
    :param path: the PNG to write (replaced atomically).
    :param labels: one name per row (default ``member 0``, ``member 1``, ...).
    :param snapshots: the most snapshots per row.
    :param crop: width in pixels of each snapshot, cut from the middle of the frame
        (default: the body's typical width with a margin, or half the frame where that is unknown).
    :param max_width: the most pixels a row may be wide (the scale shrinks to fit).
    :param title: a title above the rows.
    :returns: the path written.
    """
    labels = _check_strip(episodes, labels, snapshots)
    frame_w = episodes[0].frames.shape[2]
    if crop is None:
        crop = _default_crop(episodes, frame_w)
    crop = max(1, min(int(crop), frame_w))
    layout = _StripLayout.of(episodes, crop, max_width)
    rows = [_strip_row(e, _snapshot_picks(e, snapshots, layout.gap), crop, layout.left, layout.scale, layout.width)
            for e in episodes]
    png = _draw_strip(rows, episodes, labels, layout, crop, title)
    from ipd_zoo.fileio.atomic import atomic_write_bytes

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, png)
    return path


def _check_strip(episodes: Sequence[Episode], labels: Sequence[str] | None, snapshots: int) -> list[str]:
    if not episodes:
        raise ValueError("motion_strip needs at least one episode")
    if snapshots < 1:
        raise ValueError(f"snapshots must be >= 1, got {snapshots}")
    labels = list(labels) if labels is not None else [f"member {i}" for i in range(len(episodes))]
    if len(labels) != len(episodes):
        raise ValueError(f"{len(labels)} labels for {len(episodes)} episodes")
    heights = {e.frames.shape[1] for e in episodes}
    if len(heights) != 1:
        raise ValueError(f"the episodes' frames differ in height: {sorted(heights)}")
    return labels


@dataclass(frozen=True)
class _StripLayout:
    """Where the rows' snapshots go: one horizontal scale (pixels per metre) for every row."""

    left: float  #: the x position at the strip's left edge
    span: float  #: metres from the leftmost to the rightmost position reached
    scale: float | None  #: pixels per metre (``None``: nobody moved, snapshots spaced in time)
    gap: float | None  #: metres between snapshots that just touch
    width: int  #: pixels of a row

    @classmethod
    def of(cls, episodes: Sequence[Episode], crop: int, max_width: int) -> "_StripLayout":
        has_x = all(e.x is not None for e in episodes)
        left = min(float(e.x.min()) for e in episodes) if has_x else 0.0
        right = max(float(e.x.max()) for e in episodes) if has_x else 0.0
        span = right - left
        if not (has_x and span > 1e-6):  # nobody moved (or no positions): space snapshots in time
            return cls(left, span, None, None, max_width)
        # The camera's own scale where the path fits (the strip is then a true panorama),
        # smaller where it would be wider than max_width.
        scale = (max_width - crop) / span
        cameras = [e.px_per_metre for e in episodes if e.px_per_metre]
        if cameras:
            scale = min(scale, min(cameras))
        width = max(int(math.ceil(span * scale)) + crop, min(max_width, 640))  # room for the titles
        return cls(left, span, scale, crop / scale, width)


def _draw_strip(rows: list[np.ndarray], episodes: Sequence[Episode], labels: Sequence[str], layout: _StripLayout,
                crop: int, title: str | None) -> bytes:
    """The strip as PNG bytes: one labelled row per episode, a red line where the constraint fired."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    height = rows[0].shape[0]
    dpi = 100  # one figure pixel per frame pixel (plus room for labels): snapshots keep their detail
    fig, axes = plt.subplots(len(rows), 1, figsize=(layout.width / dpi + 1.5, len(rows) * (height / dpi + 0.35) + 0.5),
                             squeeze=False)
    for ax, row, episode, label in zip(axes[:, 0], rows, episodes, labels):
        ax.imshow(row, aspect="equal")
        ax.set_yticks([])
        ax.set_ylabel(label, rotation=0, ha="right", va="center")
        ax.set_xticks([])
        timed = layout.scale is None or spaced_in_time(episode)
        where = None
        if episode.fired_x is not None and not timed:
            where = (episode.fired_x - layout.left) * layout.scale + crop / 2
        elif episode.fired_step is not None and len(episode.steps) > 1:  # between the snapshots, by step
            first, last = float(episode.steps[0]), float(episode.steps[-1])
            where = (episode.fired_step - first) / max(1.0, last - first) * (layout.width - crop) + crop / 2
        if where is not None:
            ax.axvline(where, color="red", lw=2)
            ax.text(where, 4, f"constraint fires at step {episode.fired_step}", color="red", va="top", fontsize=8,
                    bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1})
        ax.set_title(
            f"{label}: return {episode.episode_return:.0f}, {episode.length} steps"
            + (f", {episode.x[-1] - episode.x[0]:+.2f} m" if episode.x is not None else "")
            + (", snapshots spaced in time" if timed and layout.scale is not None else ""),
            fontsize=8,
            loc="left",
        )
    if layout.scale is not None and not all(spaced_in_time(e) for e in episodes):  # some row is placed by x
        axes[-1, 0].set_xlabel(f"x position: {layout.span:.2f} m across (from {layout.left:.2f} m)")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    plt.close(fig)
    return buffer.getvalue()
