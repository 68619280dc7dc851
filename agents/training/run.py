"""Training a whole population, one member after another, resumable at any moment.

Member ``i`` trains against the frozen members ``0..i-1`` (plus any seeded peers) when its
method has peers, is frozen into the population store, and becomes a peer for member ``i+1``.
The run directory's layout is in :mod:`agents.runs.run_dir`.

Resume: kill the run at any moment and start it again with the same settings. Finished
members are kept, the member in progress continues from its last checkpoint, and
``metrics.csv`` is trimmed back to that checkpoint. Its episodes restart, so a resumed run is
not bit-identical to an uninterrupted one. A Ctrl-C (``KeyboardInterrupt``) first writes the
member's state as of its last finished iteration, so only the iteration in progress is lost;
:meth:`PopulationRun.kept` says what the directory then holds.

One writer per run directory: the run holds a :class:`~agents.runs.locks.DirectoryLock`
on it from before its first write until :meth:`PopulationRun.run` returns (or
:meth:`PopulationRun.close`); a second run on the same directory gets :class:`LockedError`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
import weakref
from pathlib import Path
from typing import Any, Callable

from ipd_zoo.core.metrics import get_metric
from ipd_zoo.envs.pipeline import uniqueness_to_peers
from ipd_zoo.envs.vector import SocialInfluenceVectorEnv, make_vector_task
from ipd_zoo.peers import FrozenMLP
from ipd_zoo.store.population import Member, Population
from ipd_zoo.versions import installed_versions

from ..learn.ppo import PPO
from ..evaluation.rollouts import evaluate_policy, evaluate_under_constraint, evaluation_seed, selection_seed
from ..evaluation.summary import summarise
from ..runs.member_record import TRAINED_AGAINST, peer_entries
from ..runs.checkpoints import (MemberState, checkpoint_bytes, checkpoint_value_heads, load_checkpoint, load_visited_states,
                          save_evaluation)
from .config import PopulationConfig
from ..runs.metrics_log import MetricsLog
from .progress_bar import progress_bar
from ..runs.locks import DirectoryLock
from ..runs.attempts import AttemptLog
from ..runs.run_dir import RunDirectory, RunDirectoryError, attempt_name, write_file, write_json
from .seeds import attempt_seed, member_seed
from .selection import BestEvaluated, BestIteration
from .thresholds import AUTO_QUANTILE, auto_threshold, cache_matches, default_threshold, store_checksum

__all__ = ["PopulationRun", "train_population", "member_seed"]

#: Metrics also written to TensorBoard.
TENSORBOARD_KEYS = ("episode_return_mean", "early_ratio", "would_be_early_ratio", "uniqueness_mean", "sps", "entropy",
                    "approx_kl")


class PopulationRun:
    """One population run in ``config.out``. Every setting is checked before anything is written.

    :param config: the settings.
    :param log: where progress lines go.
    :param lock: the directory's lock, already held by the caller (``ipd-reproduce``'s task);
        ``None``: the run takes it itself.
    :raises ~agents.runs.locks.LockedError: another process writes the directory.
    """

    def __init__(self, config: PopulationConfig, log: Callable[[str], None] = print,
                 lock: DirectoryLock | None = None):
        self.cfg = config.validate()
        self.log = log
        self.method = config.method_spec
        self.dir = RunDirectory(config.out)
        self.seed_peers, self._seed_record = self._seed_peers()
        self._check_vote_rule()
        self._check_state_samples()
        #: what an interruption leaves of the member in training: (name, iteration kept, of total)
        self.in_progress: tuple[str, int, int] | None = None
        # Checked what can be checked without the directory; now one writer only.
        self._owns_lock = lock is None
        self._lock = lock or DirectoryLock(self.dir.path, what="run directory")
        if self._owns_lock:
            self._lock.acquire()
            weakref.finalize(self, self._lock.release)  # a run dropped unfinished frees its directory
        try:
            self.dir.check_settings(config.to_dict(), PopulationConfig.from_saved)
            self._check_members()
            # Checked: from here on the run directory is written.
            for tmp in self.dir.remove_temporaries():
                self.log(f"removed {tmp.relative_to(self.dir.path)}, left by an interrupted write")
            self._note_growth()
            self.dir.create(config.to_dict())
            self.store = Population(self.dir.store, task=config.env, create=True)
            self.threshold = self._resolve_threshold()
            self.metrics = MetricsLog(self.dir.metrics)
            self.attempts = AttemptLog(self.dir.attempts)
            for index in range(config.members):  # a broken record is refused now, not mid-run
                self.attempts.missed(f"member_{index:03d}")
        except BaseException:
            self.close()
            raise
        self._note_rounding()

    def close(self) -> None:
        """Release the directory's lock if this run took it (:meth:`run` does when it ends)."""
        if self._owns_lock:
            self._lock.release()

    # ------------------------------------------------------------------ checks and set-up
    def _seed_peers(self) -> tuple[list[FrozenMLP], list[dict[str, str]]]:
        """The ``--peers-from`` peers and their ``trained_against`` entries."""
        cfg = self.cfg
        self._seed_members: list[Member] = []
        if not cfg.peers_from:
            return [], []
        source = Population(cfg.peers_from, create=False)
        if source.task is not None and source.task != cfg.env:
            raise ValueError(f"--peers-from {cfg.peers_from!r} holds a population of {source.task}, not {cfg.env}")
        kept = [m for m in source.members() if m.promoted and self._good_enough(m, cfg.peers_from)]
        #: the --peers-from members that are peers (all promoted ones without --peers-min-return)
        self._seed_members = kept
        measured = kept if cfg.peers_min_return is not None else source.members()
        if cfg.threshold == "auto" and len(measured) < 2 and not self.dir.auto_threshold.exists():
            raise ValueError(f"--threshold auto needs at least 2 members in {cfg.peers_from}"
                             + (" at or above --peers-min-return" if cfg.peers_min_return is not None else "")
                             + f", found {len(measured)}")
        return [m.policy for m in kept], peer_entries(source, [m.name for m in kept], cfg.peers_from)

    def _good_enough(self, member: Member, store: str) -> bool:
        """Whether a seeded peer clears ``--peers-min-return`` (always, without the flag)."""
        bar = self.cfg.peers_min_return
        if bar is None:
            return True
        value = member.metadata.get("final_return")
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"--peers-min-return: peer {member.name!r} of {store} records no evaluation return "
                             "(final_return, which a training run records): set it with Population.update_metadata, or run without the flag")
        if value < bar:
            self.log(f"--peers-min-return {bar:g}: peer {member.name} of {store} returned {value:.1f}: left out")
            return False
        return True

    def _check_vote_rule(self) -> None:
        """An integer vote rule k needs k peers for every member that has peers."""
        k = self.cfg.vote_rule
        if not self.method.has_peers or not isinstance(k, int):
            return
        for index in range(self.cfg.members):
            peers = len(self.seed_peers) + index
            if peers and k > peers:
                raise ValueError(
                    f"--vote-rule {k} needs at least {k} peers, but member {index} has {peers} "
                    "(the earlier members plus those from --peers-from)"
                )

    def _check_state_samples(self) -> None:
        """A state metric (``--metric state``, ``state-kernel``) needs every peer to carry its states:
        name the first that does not."""
        if not self.method.has_peers or get_metric(self.cfg.metric).kind != "state":
            return
        checked = [(self.cfg.peers_from, m) for m in self._seed_members]
        if (self.dir.store / "manifest.json").exists():
            checked += [(self.dir.store, m) for m in Population(self.dir.store, create=False).members()]
        for path, member in checked:
            if member.promoted and member.policy.states is None:
                raise ValueError(
                    f"--metric {self.cfg.metric}: peer {member.name!r} of {path} carries no state sample (frozen before "
                    "members recorded the states they visited); use peers frozen by this version, or an action metric"
                )

    def _trained_members(self) -> int:
        """Members already in the directory's store (0 without one). Reads only."""
        if not (self.dir.store / "manifest.json").exists():
            return 0
        return len(Population(self.dir.store, create=False))

    def _check_members(self) -> None:
        """``--members`` may grow a population, never drop trained members."""
        trained = self._trained_members()
        if self.cfg.members < trained:
            raise ValueError(
                f"{self.dir.path} holds {trained} trained members; --members {self.cfg.members} would leave "
                f"some out: use --members {trained} or more, or another --out"
            )

    def _note_growth(self) -> None:
        if not self.dir.settings.exists():
            return
        before = json.loads(self.dir.settings.read_text()).get("members")
        if isinstance(before, int) and self.cfg.members > before:
            self.log(f"growing the population from {before} to {self.cfg.members} members: members "
                     f"{before}..{self.cfg.members - 1} train against the earlier ones")

    def _resolve_threshold(self) -> float:
        cfg = self.cfg
        if cfg.threshold is None:
            return default_threshold(cfg.env)
        if cfg.threshold != "auto":
            return float(cfg.threshold)
        if self.dir.auto_threshold.exists():
            cached = json.loads(self.dir.auto_threshold.read_text())
            if not cache_matches(cached, cfg.peers_from):
                raise ValueError(
                    f"--peers-from {cfg.peers_from!r} changed since this run measured its threshold "
                    f"(r0 = {cached['threshold']:.4f}); use another --out"
                )
            return float(cached["threshold"])
        checksum = store_checksum(cfg.peers_from)
        seed = cfg.seed if cfg.threshold_seed is None else cfg.threshold_seed
        keep = {m.name for m in self._seed_members} if cfg.peers_min_return is not None else None
        value = auto_threshold(Population(cfg.peers_from, create=False), cfg.env, seed=seed, metric=cfg.metric,
                               names=keep)
        write_json(
            self.dir.auto_threshold,
            {"threshold": value, "peers_from": cfg.peers_from, "peers_checksum": checksum, "quantile": AUTO_QUANTILE},
        )
        self.log(
            f"threshold auto: r0 = {value:.4f} (the {AUTO_QUANTILE:.0%} quantile of the nearest-neighbour "
            f"uniqueness of {cfg.peers_from})"
        )
        return value

    def _note_rounding(self) -> None:
        cfg = self.cfg
        if cfg.timesteps % cfg.batch_size:
            self.log(
                f"note: --timesteps {cfg.timesteps} is rounded down to {cfg.iterations} whole iterations of "
                f"{cfg.batch_size} steps (--num-envs x --num-steps): {cfg.iterations * cfg.batch_size} steps per member"
            )

    # ------------------------------------------------------------------ members
    def member_seed(self, index: int) -> int:
        return member_seed(self.cfg.seed, index)

    def peers_for(self, index: int) -> list[FrozenMLP]:
        """The seeded peers and the promoted members before ``index`` (none for methods without peers)."""
        if not self.method.has_peers:
            return []
        return self.seed_peers + [m.policy for m in self._earlier(index)]

    def trained_against(self, index: int) -> list[dict[str, str]]:
        """The ``trained_against`` record of member ``index``: one entry per peer of :meth:`peers_for`."""
        if not self.method.has_peers:
            return []
        earlier = [m.name for m in self._earlier(index)]
        return self._seed_record + peer_entries(self.store, earlier, self.dir.store)

    def _earlier(self, index: int) -> list[Member]:
        return [m for m in self.store.members() if m.index < index and m.promoted]

    def make_envs(self, peers: list[FrozenMLP]) -> SocialInfluenceVectorEnv:
        """The member's training envs: the task's copies, the peers and the run's constraint."""
        cfg = self.cfg
        task = make_vector_task(cfg.env, cfg.num_envs, vectorization=cfg.vectorization, keep_task_info=False,
                                physics_threads=cfg.cores_used)
        return SocialInfluenceVectorEnv(task, peers, constraint=cfg.constraint_spec(self.threshold))

    def make_learner(self, envs: SocialInfluenceVectorEnv, seed: int, plain: bool = False) -> PPO:
        """PPO set up for the run's method, or plain PPO.

        :param envs: the member's training envs.
        :param seed: the member's seed.
        :param plain: train as plain PPO (one value head, the plain gradient step) whatever the
            method: for a member with no peers, which has nothing to be novel against (TNB's
            novelty head would learn only noise and bend the task gradient towards it).
        """
        two = self.cfg.cores_used >= 2  # the critic's half of each update on a second process
        if plain:
            return PPO(envs, self.cfg.ppo_config(), self.cfg.timesteps, seed=seed, critic_process=two)
        hooks = self.method.make_hooks(self.cfg.method_context(self.threshold))
        return PPO(envs, self.cfg.ppo_config(), self.cfg.timesteps, seed=seed, hooks=hooks, critic_process=two)

    def _trains_plain(self, name: str, peers: list[FrozenMLP]) -> bool:
        """Whether the member trains as plain PPO: when it has no peers, unless it resumes a
        checkpoint that an older version wrote with the method's own value heads (it then
        finishes as it began)."""
        if peers:
            return False
        if self.method.num_values > 1:
            heads = checkpoint_value_heads(self.dir.checkpoint(name))
            if heads is not None and heads != 1:
                self.log(f"{name}: resuming a checkpoint with {heads} value heads: it finishes as it began "
                         f"({self.method.name} without peers), not as plain PPO")
                return False
        return True

    def run(self) -> dict[str, Any]:
        """Train the members not yet in the store, then write and return the summary.

        The directory's lock is released when this returns or raises.
        """
        try:
            for index in range(self.cfg.members):
                name = f"member_{index:03d}"
                if name in self.store:
                    self.log(f"{name}: already in the store, skipped")
                    continue
                self.train_member(index, name)
            summary = self.summarise()
            write_json(self.dir.summary, summary)
            return summary
        finally:
            self.close()

    def kept(self) -> str:
        """What the directory holds after an interruption, as a sentence for the user."""
        done = len(self.store)
        parts = [f"{done} finished member{'s' if done != 1 else ''} in {self.dir.store}"]
        if self.in_progress is not None:
            name, iteration, total = self.in_progress
            if iteration:
                parts.append(f"{name} at iteration {iteration}/{total} in {self.dir.checkpoint(name)}")
            else:
                parts.append(f"{name} had not finished an iteration and starts afresh")
        return "; ".join(parts)

    def train_member(self, index: int, name: str) -> None:
        """Train member ``index`` (from its checkpoint if there is one), evaluate it, freeze it;
        under ``--retry-below``, again from a fresh seed while it misses the bar (:mod:`agents.runs.attempts`)."""
        bar, most = self.cfg.retry_below, self.cfg.attempts if self.cfg.retry_below is not None else 1
        missed = self.attempts.missed(name)
        while len(missed) < most:
            attempt = len(missed)
            trained = self._train_attempt(index, name, attempt)
            returns = trained[3].returns
            if bar is None or returns.mean() >= bar:
                self._freeze(index, name, attempt, *trained, missed=missed)
                return
            entry = {"attempt": attempt, "seed": attempt_seed(self.member_seed(index), attempt),
                     "eval_return": float(returns.mean()), "eval_return_std": float(returns.std()),
                     "steps": trained[0].global_step, "wall_time_s": trained[1].wall_time_s}
            if attempt + 1 == most and all(entry["eval_return"] >= m["eval_return"] for m in missed):
                # the last attempt is also the best: kept as it is
                self.log(f"{name}: attempt {attempt + 1} of {most} (seed {entry['seed']}) returns "
                         f"{entry['eval_return']:.1f} < {bar:g}: every attempt missed, this one is the best and is kept")
                self._freeze(index, name, attempt, *trained, missed=missed)
                return
            self.attempts.record(name, entry, self.metrics.rows(index))
            self.metrics.take(index)
            missed = missed + [entry]
            self.log(f"{name}: attempt {attempt + 1} of {most} (seed {entry['seed']}) returns "
                     f"{entry['eval_return']:.1f} < {bar:g}" + ("; training it again from a fresh seed"
                                                                if attempt + 1 < most else ""))
        # Every attempt missed: the best one again, from its checkpoint (nothing left to train).
        best = max(missed, key=lambda m: m["eval_return"])["attempt"]
        self.log(f"{name}: every attempt missed {bar:g}; keeping attempt {best + 1}, the best")
        self.metrics.restore(index, self.attempts.rows(name, best))
        trained = self._train_attempt(index, name, best)
        self._freeze(index, name, best, *trained, missed=[m for m in missed if m["attempt"] != best])

    def _train_attempt(self, index: int, name: str, attempt: int) -> tuple[PPO, MemberState, list[FrozenMLP], Any, Any, Any]:
        """Train one attempt of member ``index`` to the end (from its checkpoint if there is one), then
        choose its policy and evaluate it: ``(ppo, state, peers, evaluation, policy, chosen)``."""
        peers = self.peers_for(index)
        envs = self.make_envs(peers)
        filed = attempt_name(name, attempt)
        seed = attempt_seed(self.member_seed(index), attempt)
        ppo: PPO | None = None
        try:
            ppo = self.make_learner(envs, seed, plain=self._trains_plain(filed, peers))
            state = load_checkpoint(self.dir.checkpoint(filed), ppo)
            self.in_progress = (filed, ppo.iteration, ppo.num_iterations)
            if ppo.iteration:
                self.log(f"{filed}: resuming at iteration {ppo.iteration}/{ppo.num_iterations}")
            self.metrics.trim(index, ppo.iteration)
            self._train(ppo, index, filed, state, seed)
        finally:
            if ppo is not None:
                ppo.close()
            envs.close()
        policy, chosen = self._selection(state, seed, ppo.num_iterations, index).choose(self.cfg.select, ppo.freeze())
        evaluation = evaluate_policy(policy, self.cfg.env, self.cfg.eval_episodes, seed=evaluation_seed(seed),
                                     physics_threads=self.cfg.cores_used)
        return ppo, state, peers, evaluation, policy, chosen

    def _train(self, ppo: PPO, index: int, name: str, state: MemberState, seed: int) -> None:
        """The iterations left, each logged, scored and (every few) checkpointed (``seed``: the attempt's)."""
        from torch.utils.tensorboard import SummaryWriter  # slow to import: only when training

        if ppo.iteration >= ppo.num_iterations:  # a finished attempt, brought back: nothing to train or log
            return
        cfg, batch = self.cfg, ppo.cfg.batch_size
        best = self._selection(state, seed, ppo.num_iterations, index)
        # Under --select eval the official rule runs beside it (it only scores the logged rows), so
        # --compare-selections can evaluate its pick too; a member resumed from a checkpoint that
        # did not keep it has no whole history for it, and goes without.
        official = None
        if cfg.select == "eval" and (ppo.iteration == 0 or state.official_selection is not None):
            official = BestIteration(state.official_selection, **self._window())
        writer = SummaryWriter(str(self.dir.tensorboard(name)), purge_step=ppo.global_step or None)
        bar = progress_bar(cfg.progress, total=ppo.num_iterations * batch, initial=ppo.global_step, desc=name)
        path = self.dir.checkpoint(name)
        # The state after the last finished iteration: written on Ctrl-C, when the live one is half updated.
        snapshot: tuple[int, bytes] | None = None
        try:
            while ppo.iteration < ppo.num_iterations:
                t0 = time.perf_counter()
                m = ppo.train_iteration()
                state.wall_time_s += time.perf_counter() - t0
                self.metrics.append({"member": index, **m})
                for key in TENSORBOARD_KEYS:
                    if math.isfinite(m[key]):
                        writer.add_scalar(f"train/{key}", m[key], m["global_step"])
                t1 = time.perf_counter()
                best.offer(m, ppo.freeze)
                state.selection_time_s += time.perf_counter() - t1
                state.selection = best.state()
                if official is not None:
                    official.offer(m, ppo.freeze)
                    state.official_selection = official.state()
                state.count(m)
                bar.update(batch)
                bar.set_postfix(sps=f"{m['sps']:.0f}", ret=f"{m['episode_return_mean']:.0f}",
                                early=f"{m['early_ratio']:.2f}", refresh=False)
                snapshot = (ppo.iteration, checkpoint_bytes(ppo, state))
                if ppo.iteration % cfg.checkpoint_every == 0 or ppo.iteration == ppo.num_iterations:
                    self._write_checkpoint(name, path, *snapshot)
        except KeyboardInterrupt:
            if snapshot is not None and snapshot[0] > self.in_progress[1]:
                self._write_checkpoint(name, path, *snapshot)
            raise
        finally:
            bar.close()
            writer.close()

    def _write_checkpoint(self, name: str, path: Path, iteration: int, data: bytes) -> None:
        write_file(path, data)
        self.in_progress = (name, iteration, self.cfg.iterations)

    def _window(self) -> dict[str, int]:
        """What a training-window score must rest on (``--select-min-steps``, ``--select-min-episodes``)."""
        return {"min_steps": self.cfg.select_min_steps, "min_episodes": self.cfg.select_min_episodes}

    def _selection(self, state: MemberState, seed: int | None = None, last: int | None = None,
                   index: int = 0) -> BestIteration:
        """The member's checkpoint rule, from its checkpointed state (``seed``: the attempt's
        training seed, which ``--select eval`` draws its episodes' seeds from; ``last``: the
        learner's last iteration; ``index``: the member, whose peers judge its episodes under
        ``--select-under-constraint``)."""
        cfg = self.cfg
        window = self._window()
        if cfg.select != "eval" or seed is None:
            return BestIteration(state.selection, **window)
        episodes, env = cfg.select_episodes, cfg.env
        peers = self.peers_for(index) if cfg.select_under_constraint and self.method.enforce else []

        def evaluate(policy: FrozenMLP) -> float | tuple[float, float]:
            if peers:  # the mean action judged by the rule it trained under
                returns, cut = evaluate_under_constraint(policy, env, peers, cfg.constraint_spec(self.threshold),
                                                         episodes, seed=selection_seed(seed),
                                                         physics_threads=cfg.cores_used)
                return float(returns.mean()), float(cut.mean())
            return float(evaluate_policy(policy, env, episodes, seed=selection_seed(seed), max_states=2,
                                         physics_threads=cfg.cores_used).returns.mean())

        last = cfg.iterations if last is None else last
        return BestEvaluated(state.selection, evaluate=evaluate, every=cfg.select_every,
                             start=math.ceil(cfg.select_from * last), last=last, **window)

    def _freeze(self, index: int, name: str, attempt: int, ppo: PPO, state: MemberState, peers: list[FrozenMLP],
                evaluation: Any, policy: FrozenMLP, chosen: dict[str, Any] | None,
                missed: list[dict[str, Any]]) -> None:
        """Add the evaluated policy of ``attempt`` to the store with its metadata (``missed``: the
        other attempts, recorded beside it)."""
        cfg = self.cfg
        selection = self._selection(state)
        # The window behind the choice; for the last policy, the trailing one (as filled as it got).
        window = chosen["window"] if chosen else _as_dict(selection.window(partial=True))
        seed = attempt_seed(self.member_seed(index), attempt)
        save_evaluation(self.dir.evaluation(name), evaluation)
        spec = cfg.constraint_spec(self.threshold)
        metadata = {
            "task": cfg.env,
            "method": cfg.method,
            "threshold": self.threshold,
            "constraint": spec.rule,
            "constraint_spec": spec.to_dict(),
            "seed": seed,
            "steps": ppo.global_step,
            "wall_time_s": state.wall_time_s,
            "selection_time_s": state.selection_time_s,
            "final_return": float(evaluation.returns.mean()),
            "eval_return_std": float(evaluation.returns.std()),
            "selected": cfg.select if chosen is not None else "last",
            "selected_iteration": chosen["iteration"] if chosen else ppo.iteration,
            "selection_score": chosen["score"] if chosen else window["score"] if window else None,
            "selection_eval_return": chosen.get("eval_return") if chosen else None,
            # --select-under-constraint: the share of those episodes the constraint ended
            "selection_eval_early_ratio": chosen.get("eval_early_ratio") if chosen else None,
            "selection_episodes": window["episodes"] if window else 0,
            "selection_steps": window["steps"] if window else 0,
            "early_ratio": window["early_ratio"] if window else None,
            "early_ratio_training": state.early_ratio_training,
            "would_be_early_ratio_training": state.would_be_early_ratio_training,
            "training_episodes": state.episodes,
            # Definition 2: distance to the nearest peer it trained against, on its own states,
            # measured by the envs' pipeline (so under the run's metric).
            "uniqueness_to_peers": uniqueness_to_peers(policy, peers, evaluation.states, spec) if peers else None,
            "num_peers": len(peers),
            TRAINED_AGAINST: self.trained_against(index),
            "method_settings": cfg.to_dict()["method_settings"],
            "hidden": list(cfg.hidden),
            "versions": installed_versions(),
        }
        if cfg.compare_selections:
            metadata["eval_return_by_select"] = self._returns_by_rule(ppo, state, chosen, evaluation, seed)
        if cfg.retry_below is not None:
            metadata["attempt"] = attempt
            metadata["missed_attempts"] = missed
        method_state = ppo.hooks.metadata()
        if method_state:  # the method's own state at the end of training (Lagrangian IPD: its multiplier)
            metadata["method_state"] = method_state
        # Every member carries the states it visited, whatever the method: a later run may judge
        # its learners by them (--metric state).
        promote = cfg.peers_min_return is None or metadata["final_return"] >= cfg.peers_min_return
        self.store.freeze(policy, metadata=metadata, promote=promote, name=name, states=evaluation.sample)
        self.in_progress = None
        if not promote:
            self.log(f"{name}: eval return {metadata['final_return']:.1f} is below --peers-min-return "
                     f"{cfg.peers_min_return:g}: kept in the population, not a peer of later members")
        self.log(
            f"{name}: eval return {evaluation.returns.mean():.1f} ± {evaluation.returns.std():.1f} "
            f"({ppo.global_step} steps, {state.wall_time_s:.0f} s)"
        )

    def _returns_by_rule(self, ppo: PPO, state: MemberState, chosen: dict[str, Any] | None, evaluation: Any,
                         seed: int) -> dict[str, float]:
        """The final evaluation's mean return of the policy each --select rule would have kept, on
        the kept policy's episodes (``seed``: the attempt's): the kept one's, ``last`` and ``best``
        (when its window was ever filled), and ``eval`` only where it ran."""
        cfg = self.cfg
        returns = {cfg.select if chosen is not None else "last": float(evaluation.returns.mean())}
        official = state.official_selection if cfg.select == "eval" else state.selection
        others = {"last": ppo.freeze()}
        if official and official.get("best"):
            others["best"] = official["best"]["policy"]
        for rule, policy in others.items():
            if rule not in returns:
                played = evaluate_policy(policy, cfg.env, cfg.eval_episodes, seed=evaluation_seed(seed), max_states=2,
                                         physics_threads=cfg.cores_used)
                returns[rule] = float(played.returns.mean())
        return returns

    def summarise(self) -> dict[str, Any]:
        """Evaluation and uniqueness figures of every member in the store (``summary.json``)."""
        cfg = self.cfg
        return summarise(
            self.store,
            env=cfg.env,
            method=cfg.method,
            threshold=self.threshold,
            config=cfg.to_dict(),
            visited_states=self._visited_states,
            eval_episodes=cfg.eval_episodes,
            default_seed=self.member_seed,
            metric=cfg.metric,
        )


    def _visited_states(self, member: Member) -> Any:
        """The member's saved evaluation states; an unreadable file is derived data: evaluated again."""
        path = self.dir.evaluation(member.name)
        try:
            return load_visited_states(path)
        except RunDirectoryError as exc:
            self.log(f"{exc}: evaluating {member.name} again")
        seed = evaluation_seed(member.metadata.get("seed", self.member_seed(member.index)))
        evaluation = evaluate_policy(member.policy, self.cfg.env, self.cfg.eval_episodes, seed=seed,
                                     physics_threads=self.cfg.cores_used)
        save_evaluation(path, evaluation)
        return evaluation.states


def _as_dict(window: Any) -> dict[str, Any] | None:
    return None if window is None else dataclasses.asdict(window)


def train_population(config: PopulationConfig, log: Callable[[str], None] = print,
                     lock: DirectoryLock | None = None) -> dict[str, Any]:
    """Train (or resume) a population run; returns the summary written to ``summary.json``.

    :param config: the settings.
    :param log: where progress lines go.
    :param lock: the run directory's lock if the caller holds it (else the run takes it).
    :raises ~agents.runs.locks.LockedError: another process writes ``config.out``.
    """
    return PopulationRun(config, log, lock=lock).run()
