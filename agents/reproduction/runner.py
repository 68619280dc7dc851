"""Running a grid on Ray: one Ray task per population, side by side on the cores Ray has.

Each task takes its population's lock (:mod:`.locks`), records its pid in ``.worker_pid``
and calls :func:`~agents.training.train_population`, which resumes whatever the directory
holds. A worker killed mid-run is retried by Ray (``max_retries``); the retry finds the lock
free (the kernel dropped it with the dead process) and resumes from the last checkpoint.
The driver only submits, waits and reads ``metrics.csv`` for its status lines.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import socket
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Callable

from ipd_zoo.fileio.atomic import atomic_write_bytes

from ..training.config import PopulationConfig
from ..training.run import train_population
from ..runs.run_dir import RunDirectory
from .grid import BASELINE, Grid, Population, adopt_saved_grid, check_grid_file, write_grid_file
from ..runs.locks import DirectoryLock, LockedError
from .status_board import PopulationStatus, StatusBoard

__all__ = [
    "GridRun",
    "RayOptions",
    "SetupError",
    "init_ray",
    "population_finished",
    "train_one",
    "INTERRUPTED",
]

INTERRUPTED = "interrupted — rerun the same command to resume"
WORKER_PID = ".worker_pid"
TRAIN_LOG = "train.log"
#: Ray's session files go to the temp folder; below this much free space it fails obscurely.
MIN_TMP_FREE = 1 << 30
#: The object store holds only settings and summaries.
OBJECT_STORE_BYTES = 128 << 20


class SetupError(ValueError):
    """The grid cannot start (bad setting, busy directory, Ray missing or unreachable)."""


@dataclass(frozen=True)
class RayOptions:
    """Where the grid runs."""

    address: str | None = None
    """None: an embedded Ray on this machine; ``auto`` or ``ray://HOST:10001``: a cluster"""
    num_cpus: int | None = None
    """cores of the embedded Ray (None: all of this machine's)"""
    max_retries: int = 3
    """times Ray reruns a population whose worker died"""

    @property
    def local(self) -> bool:
        return self.address is None


def population_finished(config: PopulationConfig) -> bool:
    """The population's ``summary.json`` is written and lists every member.

    :param config: the population's settings.
    """
    path = RunDirectory(config.out).summary
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return len(summary.get("members", [])) == config.members


def _file_log(path: Path) -> Callable[[str], None]:
    """A ``log`` for train_population appending timestamped lines to ``path``."""

    def log(message: str) -> None:
        with open(path, "a") as fh:
            fh.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} [pid {os.getpid()}] {message}\n")

    return log


def train_one(config: PopulationConfig, driver_pid: int, after: Any = None) -> dict[str, Any]:
    """The body of a population's Ray task: lock, train (or resume), summarise.

    :param config: the population's settings (``progress`` off).
    :param driver_pid: the driver's pid, recorded in the lock so a rerun can tell an orphan.
    :param after: the result of a population this one builds on (Ray passes it once that one
        has finished: the dependency is the argument; the value itself is not needed).
    :return: the population's headline figures.
    """
    directory = Path(config.out)
    with DirectoryLock(directory, driver_pid=driver_pid, what="population") as lock:
        atomic_write_bytes(directory / WORKER_PID, f"{os.getpid()}\n".encode())
        log = _file_log(directory / TRAIN_LOG)
        log(f"started on {socket.gethostname()}")
        try:
            summary = train_population(config, log=log, lock=lock)
        except Exception:  # the driver prints one line; the whole story goes to the log
            log("failed:\n" + traceback.format_exc().rstrip())
            raise
        log("finished")
    return {"members": len(summary["members"]), **summary["population"]}


def _checkable(config: PopulationConfig, seeded: bool) -> PopulationConfig:
    """The settings to check before training: a seeded population's store and auto threshold
    only exist once its task's PPO population has trained, so those two are checked then."""
    if not seeded:
        return config
    threshold = None if config.threshold == "auto" else config.threshold
    return dataclasses.replace(config, peers_from=None, threshold=threshold)


def init_ray(options: RayOptions) -> Any:
    """Start (or connect to) Ray, quietly; returns the ``ray`` module.

    :param options: local or cluster.
    """
    try:
        import ray
    except ImportError:
        raise SetupError('Ray is not installed: pip install -e ".[grid]"') from None
    import logging

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no phoning home (and no internet here)
    quiet = {"log_to_driver": False, "logging_level": logging.ERROR}
    try:
        if options.local:
            tmp = tempfile.gettempdir()
            free = shutil.disk_usage(tmp).free
            if free < MIN_TMP_FREE:
                raise SetupError(f"only {free >> 20} MiB free in {tmp}, where Ray keeps its session files; "
                                 "free some space or point TMPDIR elsewhere")
            ray.init(address="local", num_cpus=options.num_cpus, include_dashboard=False,
                     object_store_memory=OBJECT_STORE_BYTES, **quiet)
        else:
            ray.init(address=options.address, **quiet)
    except SetupError:
        raise
    except Exception as exc:  # Ray's own errors: unreachable cluster, bad address, ...
        where = "a local Ray" if options.local else f"Ray at {options.address}"
        raise SetupError(f"could not start {where}: {' '.join(str(exc).split())}") from None
    return ray


def _task_error(exc: BaseException) -> BaseException:
    """The exception the task itself raised (Ray wraps it)."""
    return getattr(exc, "cause", None) or exc


@dataclass
class GridRun:
    """A grid about to run in ``out``; :meth:`prepare` checks everything, :meth:`run` trains.

    :param grid: the resolved grid.
    :param out: the output folder (absolute on a cluster).
    :param ray_options: where to run.
    :param checkpoint_every: PPO iterations between checkpoints of every population.
    :param refresh_s: seconds between status redraws.
    :param stream: where status lines go.
    """

    grid: Grid
    out: Path
    ray_options: RayOptions = field(default_factory=RayOptions)
    checkpoint_every: int = 10
    refresh_s: float = 5.0
    stream: IO[str] = field(default_factory=lambda: sys.stdout)
    bars: bool | None = None

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        #: lines to print when ``out`` holds a grid begun under an older seed rule or older defaults (it keeps them)
        self.notes: list[str] = []
        self.grid, self.notes = adopt_saved_grid(self.out, self.grid)
        self.configs: dict[Population, PopulationConfig] = {
            p: self.grid.population_config(p.task, p.method, self.out, p.cell, checkpoint_every=self.checkpoint_every)
            for p in self.grid.populations()
        }
        self._driver_lock = DirectoryLock(self.out, driver_pid=os.getpid(), what="grid output")

    # ------------------------------------------------------------------ checks
    def prepare(self) -> None:
        """Check every population's settings, the grid file and the locks; then write ``grid.json``.

        Raises :class:`SetupError` (or ``ValueError``) naming the problem; on success this
        process holds the grid's lock until :meth:`close`.
        """
        if not self.ray_options.local and not self.out.is_absolute():
            raise SetupError(f"--out {self.out} must be an absolute path on a filesystem every node sees "
                             "(the populations are written by the cluster's workers)")
        check_grid_file(self.out, self.grid)  # first: it lists every difference at once
        for population, cfg in self.configs.items():
            try:
                # unknown tasks are caught here (it makes the env); a seed store may not exist yet
                _checkable(cfg, self.grid.depends_on_baseline(population.method)).validate()
                RunDirectory(cfg.out).check_settings(cfg.to_dict(), PopulationConfig.from_saved)
            except ValueError as exc:
                raise SetupError(f"{population.label}: {exc}") from None
        try:
            self._driver_lock.acquire(orphan_wait_s=0)
        except LockedError as exc:
            raise SetupError(f"{exc} (another ipd-reproduce on the same --out?)") from None
        try:
            for cfg in self.unfinished():
                # Probe only: the task takes the lock for real. A live holder fails us at once.
                DirectoryLock(cfg.out, driver_pid=os.getpid(), what="population").acquire().release()
            write_grid_file(self.out, self.grid)
            self._link_baselines()
        except LockedError as exc:
            self.close()
            raise SetupError(str(exc)) from None
        except BaseException:
            self.close()
            raise

    def _link_baselines(self) -> None:
        """In a sweep, ``OUT/<cell>/<task>/ppo`` links to the task's one PPO population, so that
        each cell's folder reads as a grid of its own (relative links: the grid may move)."""
        if not self.grid.swept:
            return
        cells = {p.cell for p in self.configs if p.cell}
        for cell in sorted(cells):
            for task in self.grid.tasks:
                link = Population(task, BASELINE, cell).directory(self.out)
                target = Population(task, BASELINE).directory(self.out)
                relative = os.path.relpath(target, link.parent)
                if link.is_symlink() and os.readlink(link) == relative:
                    continue
                if link.exists() or link.is_symlink():
                    raise SetupError(f"{link} is in the way of the link to {target} (the cell's {BASELINE} "
                                     "baseline): remove it or use another --out")
                link.parent.mkdir(parents=True, exist_ok=True)
                os.symlink(relative, link, target_is_directory=True)

    def unfinished(self) -> list[PopulationConfig]:
        """Populations still to train (or to resume)."""
        return [cfg for cfg in self.configs.values() if not population_finished(cfg)]

    def close(self) -> None:
        """Release the grid's lock."""
        self._driver_lock.release()

    # ------------------------------------------------------------------ running
    def statuses(self) -> dict[Population, PopulationStatus]:
        """A status per population, finished ones marked so."""
        out = {}
        for population, cfg in self.configs.items():
            status = PopulationStatus(population.task, population.method, cfg.members,
                                      cfg.iterations * cfg.batch_size, Path(cfg.out), cell=population.cell)
            if population_finished(cfg):
                status.state = "finished earlier"
            out[population] = status
        return out

    def run(self) -> int:
        """Train every unfinished population; returns the exit status (0 all done, 1 a population failed,
        2 a population refused to start, 130 interrupted)."""
        statuses = self.statuses()
        todo = {cell: cfg for cell, cfg in self.configs.items() if statuses[cell].state == "queued"}
        if not todo:
            board = StatusBoard(statuses.values(), self.stream, bars=False)
            board.update()
            self._print_end(statuses)
            return 0
        ray = init_ray(self.ray_options)
        started = time.time()
        board = StatusBoard(statuses.values(), self.stream, bars=self.bars)
        failures: list[tuple[Population, BaseException]] = []
        pending: dict[Any, Population] = {}
        try:
            remote = ray.remote(num_cpus=1, max_retries=self.ray_options.max_retries)(train_one)
            pending = self._submit(remote, todo)
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=len(pending), timeout=self.refresh_s)
                for ref in ready:
                    cell = pending.pop(ref)
                    try:
                        ray.get(ref)
                        statuses[cell].state = "done"
                    except Exception as exc:  # the population's own failure: the others go on
                        statuses[cell].state = "failed"
                        failures.append((cell, _task_error(exc)))
                self._mark_running(statuses, pending.values(), started)
                board.update()
            board.close()
        except KeyboardInterrupt:
            board.close()
            print(INTERRUPTED, file=self.stream, flush=True)
            for ref in pending:  # cancelled first, so Ray does not report them failed to a driver gone
                ray.cancel(ref, force=True)
            return 130
        finally:
            ray.shutdown()  # ends the workers; their locks go with them
        for population, exc in failures:
            print(f"{population.label} failed: {type(exc).__name__}: {' '.join(str(exc).split())} "
                  f"(log: {self.configs[population].out}/{TRAIN_LOG})", file=sys.stderr, flush=True)
        self._print_end(statuses)
        if failures:
            refused = all(isinstance(e, (LockedError, ValueError)) for _, e in failures)
            return 2 if refused else 1
        return 0

    def _submit(self, remote: Any, todo: dict[Population, PopulationConfig]) -> dict[Any, Population]:
        """Submit the populations; one seeded by its task's PPO population (every sweep cell's
        shares the one) gets that population's ref as an argument, so Ray starts it only once
        the PPO population is done."""
        refs: dict[Population, Any] = {}
        order = sorted(todo, key=lambda p: self.grid.depends_on_baseline(p.method))  # baselines first
        for population in order:
            seeded = self.grid.depends_on_baseline(population.method)
            after = refs.get(Population(population.task, BASELINE)) if seeded else None
            refs[population] = remote.remote(todo[population], os.getpid(), after)
        return {ref: population for population, ref in refs.items()}

    def _mark_running(self, statuses: dict, cells: Any, started: float) -> None:
        """A pending population is running once a worker of this run wrote its pid."""
        for cell in cells:
            pid_file = statuses[cell].directory / WORKER_PID
            try:
                if pid_file.stat().st_mtime >= started - 1:
                    statuses[cell].state = "running"
            except OSError:
                pass

    def _print_end(self, statuses: dict[Population, PopulationStatus]) -> None:
        done = sum(s.state in ("done", "finished earlier") for s in statuses.values())
        layout = "OUT/<task>/<method>" + (", OUT/<cell>/<task>/<method>" if self.grid.swept else "")
        print(f"\n{done}/{len(statuses)} populations complete in {self.out} "
              f"({layout}: summary.json, metrics.csv, population/, {TRAIN_LOG}; grid: grid.json)",
              file=self.stream)
        target = f"{self.out}/<cell>" if self.grid.swept else str(self.out)
        print(f"report: python scripts/report.py {target} --out REPORT_DIR (or ipd-report)", file=self.stream,
              flush=True)
