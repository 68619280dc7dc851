"""Command line of ``scripts/watch.py`` (also installed as ``ipd-watch``): film a population.

    ipd-watch runs/hopper-ipd/population                 # every member
    ipd-watch runs/hopper-ipd/population --member 2      # one member, by index or name

For each member: one deterministic episode rendered off-screen, written as a video
(``member_NNN.mp4`` or ``.gif``), and one motion strip of all the filmed members
(``motion_strip.png``). Against ``--peers`` (default: the peers each member trained against,
as its ``trained_against`` record names them, seeded peers included) the uniqueness constraint
is measured at the store's threshold, and the strip marks where it would have ended the
episode. A member frozen before that record is measured against the members before it, and a
line says so. For a MuJoCo walker each member's gait descriptors (foot contacts,
torso height and pitch, forward velocity, stride frequency) are printed from the same episode
run once more without rendering, with its state uniqueness (min and mean) when the run's
``summary.json`` records it. Errors are one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import NoReturn, Sequence

from .arguments import positive_int
from ..runs.run_dir import RunDirectory
from .extras import require
from .command import OneLineParser, fail, guarded
from .outputs import OutputError, check_output_folder

__all__ = ["build_parser", "main"]

PROG = "ipd-watch"
PEER_CHOICES = ("trained", "others", "earlier", "none")


def _size(text: str) -> int:
    value = positive_int(text)
    if value < 16 or value % 2:
        raise argparse.ArgumentTypeError(f"frame sizes must be even and at least 16, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The ``ipd-watch`` argument parser (every flag documented)."""
    p = OneLineParser(
        prog=PROG,
        description="Render the members of a population store off-screen: one video per member "
        "and a motion strip of them all, with where the uniqueness constraint would have fired.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("store", type=Path, help="population store directory (a run's DIR/population)")
    p.add_argument("--member", action="append", default=None,
                   help="member to film, by index or name (repeat for several; default: all)")
    p.add_argument("--peers", default="trained",
                   help="what each member is measured against: 'trained' (the peers it trained against, "
                   "from its record), 'others' (the other members), 'earlier' (members before it), 'none', "
                   "or another store's directory")
    p.add_argument("--threshold", type=float, default=None,
                   help="r0 of the constraint (default: the threshold the members were trained with, "
                   "else the task's default)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default: watch/ next to the store, i.e. inside its run directory)")
    p.add_argument("--format", choices=("mp4", "gif"), default="mp4", help="video format")
    p.add_argument("--seed", type=int, default=0, help="seed of each episode's reset")
    p.add_argument("--max-steps", type=positive_int, default=None,
                   help="stop each episode after this many steps (default: the task's time limit)")
    p.add_argument("--width", type=_size, default=320, help="frame width in pixels")
    p.add_argument("--height", type=_size, default=240, help="frame height in pixels")
    p.add_argument("--every", type=positive_int, default=1, help="keep every N-th frame (a shorter, faster video)")
    p.add_argument("--snapshots", type=positive_int, default=10, help="snapshots per member in the motion strip")
    p.add_argument("--shadows", action="store_true", help="render shadows and reflections (slow without a GPU)")
    return p


def _fail(message: str) -> NoReturn:
    fail(PROG, message)


def _select(store, wanted: Sequence[str] | None) -> list:
    members = store.members()
    if not members:
        _fail(f"{store.path} holds no members")
    if not wanted:
        return members
    chosen = []
    for key in wanted:
        try:
            chosen.append(store[int(key)] if key.lstrip("-").isdigit() else store[key])
        except (KeyError, IndexError):
            names = ", ".join(f"{m.index} ({m.name})" for m in members)
            _fail(f"no member {key!r} in {store.path}; members: {names}")
    return chosen


def _threshold(args: argparse.Namespace, store) -> float:
    if args.threshold is not None:
        if not args.threshold >= 0:
            _fail(f"--threshold must be >= 0, got {args.threshold}")
        return args.threshold
    recorded = set()
    for m in store.members():
        value = m.metadata.get("threshold")
        if value is None:
            continue
        # A hand-edited or foreign store may hold anything here: name the member, not a traceback.
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            _fail(f"{m.name} in {store.path} records threshold {value!r}, not a number >= 0; "
                  "pass --threshold R0 to choose one")
        recorded.add(float(value))
    if len(recorded) == 1:
        return recorded.pop()
    from agents.training import default_threshold

    return default_threshold(store.task)


def _trained_peers(member, store, everyone: list) -> list:
    """The peers ``member`` trained against, from its record; without one, the members before it."""
    from ..runs.member_record import TRAINED_AGAINST, PeerRecordError, recorded_peers

    try:
        peers = recorded_peers(member, store)
    except PeerRecordError as exc:
        _fail(str(exc))
    if peers is None:
        print(f"{member.name}: no {TRAINED_AGAINST} record (frozen by an older version): "
              "measured against the members before it", flush=True)
        peers = [m.policy for m in everyone if m.index < member.index]
    return peers


def _check_dims(population, task: str, dims: tuple[int, int], what: str) -> None:
    """Every member's policy must fit the task: name the first that does not, with both sizes."""
    for m in population.members():
        got = (m.policy.obs_dim, m.policy.act_dim)
        if got != dims:
            _fail(f"{what}{m.name} in {population.path} takes obs_dim={got[0]} and gives act_dim={got[1]}, "
                  f"but {task} has obs_dim={dims[0]}, act_dim={dims[1]}")


def _behaviour_line(member, task: str, seed: int, summary: dict) -> str | None:
    """The member's gait descriptors (one deterministic episode) and recorded state uniqueness, or None."""
    from ..evaluation.gait import descriptor_names, gait_descriptors

    try:
        descriptor_names(task)
    except ValueError:  # not a MuJoCo walker: no feet to read
        return None
    d = gait_descriptors(member.policy, task, 1, seed=seed)
    contacts = ", ".join(f"{k[len('contact_'):]} {v:.2f}" for k, v in d.items() if k.startswith("contact_"))
    text = (f"{member.name} gait: contact {contacts}; torso height {d['torso_height']:.2f} m, pitch "
            f"{d['torso_pitch']:+.2f} rad; forward velocity {d['forward_velocity']:+.2f} m/s; stride "
            f"{d['stride_frequency']:.2f} Hz")
    row = next((r for r in summary.get("members", []) if r.get("name") == member.name), {})
    if row.get("state_uniqueness_min") is not None and row.get("state_uniqueness_mean") is not None:
        text += (f"; state uniqueness min {row['state_uniqueness_min']:.3f} / mean {row['state_uniqueness_mean']:.3f}"
                 " (summary.json)")
    return text


def _summary(store) -> dict:
    """The run's ``summary.json`` next to the store, if it is there and readable (else empty)."""
    import json

    try:
        found = json.loads(RunDirectory(store.path.parent).summary.read_text())
    except (OSError, ValueError):
        return {}
    return found if isinstance(found, dict) else {}


def main(argv: Sequence[str] | None = None) -> None:
    """Run ``ipd-watch``; exits with status 2 and a one-line message on bad input, 130 on Ctrl-C.

    :param argv: the arguments (default: ``sys.argv[1:]``).
    """
    args = build_parser().parse_args(argv)
    require(PROG, "render", "matplotlib", *(("imageio_ffmpeg",) if args.format == "mp4" else ()))
    with guarded(PROG):
        _watch(args)


def _watch(args: argparse.Namespace) -> None:
    from ipd_zoo import Population, PopulationError

    from ..runs.member_record import recorded_constraint
    from ..reporting.rendering import RenderError, check_gl, motion_strip, record_episode, task_dims, write_video

    try:
        store = Population(args.store)
    except PopulationError as exc:
        _fail(str(exc))
    if store.task is None:
        _fail(f"{store.path} holds no members")
    chosen = _select(store, args.member)
    everyone = store.members()
    external = None
    if args.peers not in PEER_CHOICES:
        try:
            external = Population(args.peers)
        except PopulationError as exc:
            _fail(f"--peers: {exc}")
        if external.task != store.task:
            _fail(f"--peers {args.peers} holds a population of {external.task}, not {store.task}")
    threshold = _threshold(args, store)
    try:
        check_gl()
        dims = task_dims(store.task)
    except RenderError as exc:
        _fail(str(exc))
    _check_dims(store, store.task, dims, "")
    if external is not None:
        _check_dims(external, store.task, dims, "--peers: ")

    out = args.out if args.out is not None else store.path.parent / "watch"
    try:
        check_output_folder(out, "--out" if args.out is not None else "output folder")
    except OutputError as exc:
        _fail(str(exc))
    print(f"filming {len(chosen)} member{'s' if len(chosen) != 1 else ''} of {store.task} into {out}", flush=True)
    episodes, labels = [], []
    summary = _summary(store)
    for member in chosen:
        if external is not None:
            peers = external.peers()
        elif args.peers == "trained":
            peers = _trained_peers(member, store, everyone)
        elif args.peers == "others":
            peers = [m.policy for m in everyone if m.name != member.name]
        elif args.peers == "earlier":
            peers = [m.policy for m in everyone if m.index < member.index]
        else:
            peers = []
        try:
            episode = record_episode(
                member.policy, store.task, seed=args.seed, max_steps=args.max_steps, width=args.width,
                height=args.height, every=args.every, peers=peers, threshold=threshold if peers else None,
                constraint=recorded_constraint(member), shadows=args.shadows,
            )
            video = write_video(episode.frames, out / f"{member.name}.{args.format}", fps=episode.fps)
        except (RenderError, ValueError) as exc:
            _fail(f"{member.name}: {exc}")
        against = f"constraint (r0 = {threshold:g}, {len(peers)} peer{'s' if len(peers) != 1 else ''})"
        if not peers:
            verdict = "no peers to compare with"
        elif episode.fired_step is None:
            verdict = f"{against} never fires"
        else:
            verdict = f"{against} would fire at step {episode.fired_step}"
        moved = f", {episode.x[-1] - episode.x[0]:+.2f} m" if episode.x is not None else ""
        print(f"{member.name}: return {episode.episode_return:.1f}, {episode.length} steps{moved}; {verdict}; {video}",
              flush=True)
        behaviour = _behaviour_line(member, store.task, args.seed, summary)
        if behaviour:
            print(behaviour, flush=True)
        episodes.append(episode)
        labels.append(member.name)
    strip = motion_strip(episodes, out / "motion_strip.png", labels=labels, snapshots=args.snapshots,
                         title=f"{store.task}: {store.path}")
    print(f"motion strip: {strip}")


if __name__ == "__main__":
    main()
