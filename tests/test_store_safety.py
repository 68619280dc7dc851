"""The population store under hostile conditions: two writers, a reader beside a writer, edited
architectures, FIFOs and devices in place of files, a symlinked ``members/``, old-format stores
and a full disk (issue 19)."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from ipd_zoo.peers import FrozenMLP
from ipd_zoo.store import (
    MissingPopulationError,
    OldFormatError,
    Population,
    PopulationError,
    PopulationLockedError,
    PopulationWriteError,
)
from ipd_zoo.store.files import MAX_WEIGHTS_BYTES

ROOT = Path(__file__).resolve().parents[1]
OBS, ACT = 5, 2
TASK = "Hopper-v4"


def make_mlp(seed: int) -> FrozenMLP:
    rng = np.random.default_rng(seed)
    return FrozenMLP(
        weights=(rng.normal(size=(OBS, 8)), rng.normal(size=(8, ACT))),
        biases=(rng.normal(size=8), rng.normal(size=ACT)),
        activations=("tanh", "tanh"),
        obs_mean=rng.normal(size=OBS),
        obs_std=rng.uniform(0.5, 2.0, size=OBS),
        obs_clip=1.0,
    )


def obs_batch() -> np.ndarray:
    return np.random.default_rng(0).normal(scale=3.0, size=(64, OBS))


def python(code: str, *args: str, **kwargs) -> subprocess.Popen:
    """A child Python running ``code`` with this checkout first on its path."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code), *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


@pytest.fixture
def store(tmp_path) -> Path:
    pop = Population(tmp_path / "pop", task=TASK, create=True)
    pop.freeze(make_mlp(0))
    pop.freeze(make_mlp(1))
    pop.close()
    return pop.path


class Deadline:
    """Fail instead of hanging: a read that blocks forever raises after ``seconds``."""

    def __init__(self, seconds: int):
        self.seconds = seconds

    def __enter__(self):
        def expire(*_):
            raise TimeoutError(f"still blocked after {self.seconds} s")

        self.old = signal.signal(signal.SIGALRM, expire)
        signal.alarm(self.seconds)

    def __exit__(self, *exc):
        signal.alarm(0)
        signal.signal(signal.SIGALRM, self.old)


# ---------------------------------------------------------------------- one writer per store
FREEZER = """
    import os, sys, time
    import numpy as np
    from ipd_zoo.peers import FrozenMLP
    from ipd_zoo.store import Population, PopulationLockedError
    path, tag, go = sys.argv[1], sys.argv[2], sys.argv[3]
    pop = Population(path)                      # a reader; its first freeze makes it the writer
    print("ready", flush=True)
    while not os.path.exists(go):
        time.sleep(0.01)
    rng = np.random.default_rng(len(tag))
    for i in range(12):
        mlp = FrozenMLP((rng.normal(size=(5, 8)), rng.normal(size=(8, 2))), (np.zeros(8), np.zeros(2)), ("tanh", "tanh"))
        try:
            member = pop.freeze(mlp, name=f"{tag}_{i:02d}")
        except PopulationLockedError as exc:
            print(exc, file=sys.stderr)
            sys.exit(3)
        print(member.name, flush=True)
    time.sleep(1.0)                             # still the writer: the other one must not slip in
"""


def test_two_processes_freezing_into_one_store_lose_nothing(store, tmp_path):
    go = tmp_path / "go"
    procs = {tag: python(FREEZER, str(store), tag, str(go)) for tag in ("a", "b")}
    assert [p.stdout.readline().strip() for p in procs.values()] == ["ready", "ready"]
    go.touch()
    results = {tag: (p.wait(timeout=120), *p.communicate()) for tag, p in procs.items()}
    reported = {line for _, out, _ in results.values() for line in out.split() if line != "ready"}
    manifest = json.loads((store / "manifest.json").read_text())
    listed = {e["name"] for e in manifest["members"]}
    assert listed == {"member_000", "member_001"} | reported  # every reported member, nothing else
    codes = sorted(code for code, _, _ in results.values())
    assert codes == [0, 3], results  # one writer; the other refused, not silently merged
    (winner,) = [tag for tag, (code, _, _) in results.items() if code == 0]
    (loser,) = [tag for tag, (code, _, _) in results.items() if code == 3]
    assert len(reported) == 12 and all(n.startswith(winner) for n in reported)
    refusal = results[loser][2].strip()
    assert "\n" not in refusal and f"population store {store}" in refusal
    assert f"pid {procs[winner].pid} on " in refusal
    assert len(Population(store)) == 14  # and it loads


HOLDER = """
    import sys, time
    from ipd_zoo.store import Population
    pop = Population(sys.argv[1], create=True)  # a trainer: the writer from the start
    print("holding", flush=True)
    sys.stdin.readline()
"""


def test_a_second_writer_is_refused_and_readers_keep_working(store):
    holder = python(HOLDER, str(store), stdin=subprocess.PIPE)
    try:
        assert holder.stdout.readline().strip() == "holding"
        with pytest.raises(PopulationLockedError, match=rf"population store {store} .*pid {holder.pid} on ") as info:
            Population(store, create=True)
        assert info.value.holder["pid"] == holder.pid and info.value.directory == store
        reader = Population(store)  # reading takes no lock
        assert len(reader) == 2 and len(reader.peers()) == 2 and not reader.writing
        with pytest.raises(PopulationLockedError, match="being written by another process"):
            reader.freeze(make_mlp(5))
        assert len(Population(store)) == 2
    finally:
        holder.stdin.close()
        holder.wait(timeout=60)
    with Population(store, writer=True) as pop:  # the holder is gone: its lock went with it
        assert pop.writing
        pop.freeze(make_mlp(5))
    assert not pop.writing and len(Population(store)) == 3


def test_objects_of_one_process_share_the_lock_until_the_last_lets_go(store):
    first = Population(store, writer=True)
    second = Population(store, create=True)
    first.freeze(make_mlp(5))
    assert second.freeze(make_mlp(6)).name == "member_003"  # each change re-reads the store
    first.close()
    assert second.writing
    probe = "from ipd_zoo.store import Population; import sys; Population(sys.argv[1], writer=True)"
    assert python(probe, str(store)).wait(timeout=60) == 1  # still held by `second`
    second.close()
    child = python(probe, str(store))
    assert child.wait(timeout=60) == 0, child.communicate()


def test_a_forked_child_does_not_inherit_the_writers_lock(store):
    pop = Population(store, writer=True)
    pid = os.fork()
    if pid == 0:  # the child: the parent still writes, so the child's change must be refused
        try:
            pop.freeze(make_mlp(7))
            code = 1
        except PopulationLockedError:
            code = 0
        except BaseException:
            code = 2
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    assert pop.freeze(make_mlp(8)).name == "member_002"  # the parent's lock is intact
    pop.close()
    assert [m.name for m in Population(store)] == ["member_000", "member_001", "member_002"]


READER = """
    import sys
    from ipd_zoo.store import Population
    opened = 0
    while True:
        try:
            Population(sys.argv[1]).peers()
        except Exception as exc:                # a reader may never see a broken store either
            print("reader failed:", exc, file=sys.stderr)
            sys.exit(1)
        opened += 1
        if opened > 20 and sys.stdin.readline().strip() == "stop":
            break
    print(opened)
"""


@pytest.mark.slow
def test_a_reader_looping_beside_a_freezing_writer_never_breaks_it(store):
    reader = python(READER, str(store), stdin=subprocess.PIPE)
    pop = Population(store, create=True)
    try:
        for i in range(30):
            pop.freeze(make_mlp(10 + i))
            reader.stdin.write("go\n")
            reader.stdin.flush()
        reader.stdin.write("stop\n")
        reader.stdin.flush()
        out, err = reader.communicate(timeout=120)
    finally:
        pop.close()
    assert reader.returncode == 0, err
    assert int(out) > 20
    assert [m.index for m in Population(store)] == list(range(32))


def test_readers_delete_nothing(store):
    leftovers = [store / ".tmp-manifest.json-x", store / "members" / ".tmp-member_009-x"]
    leftovers[0].write_text("{")
    leftovers[1].mkdir()
    for _ in range(3):
        assert len(Population(store)) == 2
    assert all(p.exists() for p in leftovers)
    Population(store).promote("member_000")  # the writer cleans them (under the lock)
    assert not any(p.exists() for p in leftovers)


def test_a_symlinked_members_folder_is_refused_and_not_deleted_through(store, tmp_path):
    outside = tmp_path / "elsewhere"
    (store / "members").rename(outside)
    (outside / ".tmp-precious").write_text("not the store's")
    (store / "members").symlink_to(outside)
    with pytest.raises(PopulationError, match=r"members is a symbolic link"):
        Population(store)
    with pytest.raises(PopulationError, match=r"members is a symbolic link"):
        Population(store, create=True)
    assert (outside / ".tmp-precious").read_text() == "not the store's"


# ---------------------------------------------------------------------- the checksum
@pytest.mark.parametrize("edit", [("obs_clip", 5.0), ("activations", ["relu", "tanh"]), ("normalised", False)])
def test_an_edited_architecture_is_refused(store, edit):
    key, value = edit
    path = store / "members" / "member_001" / "member.json"
    record = json.loads(path.read_text())
    record["architecture"][key] = value
    path.write_text(json.dumps(record))
    with pytest.raises(PopulationError, match=r"member_001.*member.json was edited: its architecture"):
        Population(store)


def test_edited_metadata_is_not_a_corruption(store):
    path = store / "members" / "member_001" / "member.json"
    record = json.loads(path.read_text())
    record["metadata"]["note"] = "added by hand"
    path.write_text(json.dumps(record))
    assert Population(store)["member_001"].metadata["note"] == "added by hand"


# ---------------------------------------------------------------------- files that are not files
@pytest.mark.parametrize("file", ["manifest.json", "members/member_001/member.json", "members/member_001/weights.npz"])
def test_a_fifo_in_place_of_a_file_is_refused_at_once(store, file):
    (store / file).unlink()
    os.mkfifo(store / file)
    t0 = time.monotonic()
    with Deadline(20), pytest.raises(PopulationError, match=rf"{file}.* is not a regular file \(it is a FIFO\)"):
        Population(store)
    assert time.monotonic() - t0 < 5


def test_weights_linked_to_dev_zero_are_refused(store):
    weights = store / "members" / "member_001" / "weights.npz"
    weights.unlink()
    weights.symlink_to("/dev/zero")
    with Deadline(20), pytest.raises(PopulationError, match=r"member_001.*weights.npz is a symbolic link"):
        Population(store)


def test_a_file_over_the_size_limit_is_refused_naming_it(store):
    weights = store / "members" / "member_001" / "weights.npz"
    os.truncate(weights, MAX_WEIGHTS_BYTES + 1)  # sparse: costs no disk
    with Deadline(20), pytest.raises(PopulationError, match=rf"member_001.*weights.npz is {MAX_WEIGHTS_BYTES + 1} bytes, more than"):
        Population(store)


# ---------------------------------------------------------------------- old stores and the migration
def to_format_1(store: Path, keep: tuple[str, ...] = ()) -> None:
    """Rewrite a store as today's (format 1) code writes it; ``keep`` members stay in format 2."""
    manifest = json.loads((store / "manifest.json").read_text())
    for entry in manifest["members"]:
        if entry["name"] in keep:
            continue
        path = store / "members" / entry["name"] / "member.json"
        record = json.loads(path.read_text())
        record = {k: record[k] for k in ("name", "index", "architecture", "metadata")} | {"sha256": record["weights_sha256"]}
        path.write_text(json.dumps(record, indent=2) + "\n")
        (path.parent / "states.npz").unlink(missing_ok=True)  # format 1 kept no state sample
    (store / "manifest.json").write_text(json.dumps(manifest | {"version": 1}, indent=2) + "\n")


def migrate_cli(*paths: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "ipd_zoo.store.migrate", *map(str, paths)],
                          env=env, capture_output=True, text=True, timeout=120)


def test_an_old_store_is_refused_with_the_command_that_migrates_it(store):
    before = [m.policy(obs_batch()) for m in Population(store)]
    to_format_1(store)
    with pytest.raises(OldFormatError, match=rf"format version 1.*python -m ipd_zoo.store.migrate {store}") as info:
        Population(store)
    assert info.value.command == f"python -m ipd_zoo.store.migrate {store}" and info.value.version == 1

    done = migrate_cli(store)
    assert done.returncode == 0 and done.stderr == "" and "2 member(s) rewritten" in done.stdout
    after = [m.policy(obs_batch()) for m in Population(store)]
    assert all(np.array_equal(a, b) for a, b in zip(before, after)) and len(after) == 2
    again = migrate_cli(store)  # idempotent
    assert again.returncode == 0 and "nothing to do" in again.stdout
    assert len(Population(store)) == 2


def test_an_interrupted_migration_is_finished_by_the_same_command(store):
    to_format_1(store, keep=("member_000",))  # member_000 already rewritten, the manifest not yet
    done = migrate_cli(store)
    assert done.returncode == 0 and "1 member(s) rewritten" in done.stdout
    assert len(Population(store)) == 2


def test_migrating_a_tampered_old_store_changes_nothing(store):
    to_format_1(store)
    weights = store / "members" / "member_001" / "weights.npz"
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0xFF
    weights.write_bytes(bytes(data))
    manifest = (store / "manifest.json").read_bytes()
    failed = migrate_cli(store)
    assert failed.returncode == 2 and "Traceback" not in failed.stderr
    assert failed.stderr.count("\n") == 1 and "member_001" in failed.stderr and "sha256" in failed.stderr
    assert (store / "manifest.json").read_bytes() == manifest


def test_migrate_refuses_a_missing_store_and_a_busy_one(store, tmp_path):
    missing = migrate_cli(tmp_path / "nowhere")
    assert missing.returncode == 2 and missing.stderr.startswith("error: no population store at")
    assert missing.stderr.count("\n") == 1 and "Traceback" not in missing.stderr
    with Population(store, writer=True):
        busy = migrate_cli(store)
    assert busy.returncode == 2 and f"pid {os.getpid()} on " in busy.stderr and busy.stderr.count("\n") == 1


# ---------------------------------------------------------------------- messages
def test_a_write_error_names_the_operation_and_the_file(store, monkeypatch):
    pop = Population(store, create=True)

    def full_disk(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    with monkeypatch.context() as m:
        m.setattr(os, "fsync", full_disk)
        with pytest.raises(PopulationWriteError, match=r"cannot write .*member_002.*weights.npz: No space left on device") as info:
            pop.freeze(make_mlp(2))
    assert info.value.errno == errno.ENOSPC and isinstance(info.value, OSError)
    assert [m.name for m in Population(store)] == ["member_000", "member_001"]  # nothing lost
    assert pop.freeze(make_mlp(2)).name == "member_002"  # and the store is usable again
    assert not [p for p in (store / "members").iterdir() if p.name.startswith(".tmp-")]


def test_the_missing_store_error_carries_what_a_command_line_needs(tmp_path):
    run = tmp_path / "run"
    Population(run / "population", create=True).close()
    with pytest.raises(MissingPopulationError) as info:
        Population(run)
    error = info.value
    assert error.path == run and error.suggestion == run / "population" and not error.damaged
    assert isinstance(error, FileNotFoundError) and "\n" not in str(error)
    assert "check the path" in str(error) and "create=True" in str(error)
