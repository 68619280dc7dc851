"""Compare two forms of the state metric on trained members (docs/mechanics.md, "The state metric").

For every member of the given stores: a reference state sample (its evaluation episodes, as
training records at freeze) and fresh deterministic episodes under other seeds. Then for every
(learner, peer) pair, the per-step distance of the learner's fresh states to the peer's sample
in two forms, both in the peer's standardised space (root mean square over dimensions):

* ``nn``: the nearest state of the peer's whole sample (what ``metric="state"`` computes);
* ``time``: the nearest among the peer's states whose time step is within ``--window`` of t
  (the peer's last steps where its episodes ended before t).

Printed: each form's mean distance for a member to its own sample (the noise floor), to members
of the same mode (hop alike) and to members of another mode (stand, fall); and, at each
threshold, how long the learner's episodes last under the default cumulative rule with that
peer alone, as a fraction of their natural length, and the share cut within their first 50 steps.
Evaluation rollouts only; the stores are only read.

    python scripts/state_metric_forms.py /tmp/fresh/runs/hopper-ipd/population \\
        /work/e-runs/g999-s2/population /work/e-runs/g995-s2/population /work/e-runs/g995-s3/population
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass

import numpy as np

from agents.evaluation.rollouts import evaluate_policy
from ipd_zoo import ConstraintSpec, Population, UniquenessConstraint
from ipd_zoo.envs.state_scorer import StateScorer, standardisation
from ipd_zoo.envs.vector import make_vector_task
from ipd_zoo.peers.states import StateSample

EARLY = 50  # "in its first steps"


@dataclass
class Subject:
    label: str
    mode: str
    sample: StateSample  # the reference sample, as recorded at freeze
    episodes: list[np.ndarray]  # fresh episodes: (T_e, obs_dim) each
    returns: float


def fresh_episodes(policy, task: str, episodes: int, seed: int) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Every state of ``episodes`` deterministic episodes, per episode; their returns and final x."""
    envs = make_vector_task(task, episodes, keep_task_info=False)
    low, high = envs.single_action_space.low, envs.single_action_space.high
    obs, _ = envs.reset(seed=seed)
    running = np.ones(episodes, dtype=bool)
    traces: list[list[np.ndarray]] = [[] for _ in range(episodes)]
    returns, final_x = np.zeros(episodes), np.zeros(episodes)
    while running.any():
        for e in np.flatnonzero(running):
            traces[e].append(obs[e].copy())
            final_x[e] = envs.envs[e].unwrapped.data.qpos[0]
        obs, reward, term, trunc, _ = envs.step(np.clip(policy(obs), low, high))
        returns += reward * running
        running &= ~(term | trunc)
    envs.close()
    return [np.array(t) for t in traces], returns, final_x


def mode_of(lengths: np.ndarray, final_x: np.ndarray) -> str:
    """``falls`` (episodes end early), ``stands`` (long episodes, little progress) or ``hops``."""
    if np.mean(lengths) < 500:
        return "falls"
    return "stands" if np.mean(final_x) < 1.5 else "hops"


class TimeForm:
    """Nearest among the peer's states at time steps ``t - w .. t + w`` (standardised like ``nn``)."""

    def __init__(self, sample: StateSample, window: int):
        mean, scale = standardisation(sample)
        self.mean, self.scale, self.window = mean, scale, window
        self.z = (sample.obs - mean) / scale
        self.steps = sample.steps
        self.last = int(sample.steps.max())

    def __call__(self, trace: np.ndarray) -> np.ndarray:
        z = (trace - self.mean) / self.scale
        out = np.empty(len(trace))
        for t in range(len(trace)):
            c = min(t, self.last)  # past the peer's longest episode: its last states
            near = np.abs(self.steps - c) <= self.window
            if not near.any():
                near = self.steps == self.steps[np.argmin(np.abs(self.steps - c))]
            out[t] = np.sqrt(((self.z[near] - z[t]) ** 2).mean(axis=1).min())
        return out


def episode_kept(per_episode: list[np.ndarray], r0: float) -> tuple[float, float]:
    """Mean fraction of each episode's natural length kept under the default cumulative rule at
    ``r0`` with one peer, and the share of episodes it ends within their first ``EARLY`` steps."""
    spec = ConstraintSpec(threshold=r0)
    kept, early = [], 0
    for d in per_episode:
        constraint = UniquenessConstraint(spec, 1, num_envs=1)
        length = len(d)
        for t in range(len(d)):
            if constraint.step(d[t : t + 1, None]).terminated[0]:
                length = t + 1
                break
        kept.append(length / len(d))
        early += length < min(EARLY, len(d))
    return float(np.mean(kept)), early / len(per_episode)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("stores", nargs="+", help="population stores (read only)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per sample and per fresh run")
    parser.add_argument("--window", type=int, default=5, help="the time form's window, +- steps")
    parser.add_argument("--thresholds", type=float, nargs="+", default=[0.25, 0.5, 1.0, 2.0])
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args(argv)

    subjects: list[Subject] = []
    for path in args.stores:
        store = Population(path)
        for m in store.members():
            seed = int(m.metadata.get("seed", m.index))
            ref = evaluate_policy(m.policy, store.task, args.episodes, seed=10_000 + seed)
            traces, returns, final_x = fresh_episodes(m.policy, store.task, args.episodes, 20_000 + seed)
            mode = mode_of(np.array([len(t) for t in traces]), final_x)
            label = f"{path.rstrip('/').split('/')[-2]}/{m.name}"
            subjects.append(Subject(label, mode, ref.sample, traces, float(returns.mean())))
            print(f"{label}: return {returns.mean():.0f}, length {np.mean([len(t) for t in traces]):.0f}, "
                  f"x {final_x.mean():.1f} m -> {mode}", file=sys.stderr)

    forms = {}
    for j, peer in enumerate(subjects):
        nn, tf = StateScorer([peer.sample], peer.sample.obs_dim), TimeForm(peer.sample, args.window)
        for i, learner in enumerate(subjects):
            forms[i, j] = {"nn": [nn(t)[:, 0] for t in learner.episodes], "time": [tf(t) for t in learner.episodes]}

    def relation(i: int, j: int) -> str:
        if i == j:
            return "self (noise floor)"
        return "same mode" if subjects[i].mode == subjects[j].mode else "other mode"

    figures: dict = {"members": [(s.label, s.mode, s.returns) for s in subjects], "forms": {}}
    for form in ("nn", "time"):
        rows = {}
        for (i, j), d in forms.items():
            rows.setdefault(relation(i, j), []).append((i, j, float(np.concatenate(d[form]).mean())))
        print(f"\nform {form}: mean per-step distance of a member's fresh states to a peer's sample")
        out = {}
        for rel in ("self (noise floor)", "same mode", "other mode"):
            values = np.array([v for _, _, v in rows.get(rel, [])])
            if not len(values):
                continue
            entry = {"pairs": len(values), "median": float(np.median(values)), "min": float(values.min()),
                     "max": float(values.max())}
            for r0 in args.thresholds:
                kept = [episode_kept(forms[i, j][form], r0) for i, j, _ in rows[rel]]
                entry[f"kept@{r0}"] = float(np.mean([k for k, _ in kept]))
                entry[f"early@{r0}"] = float(np.mean([e for _, e in kept]))
            out[rel] = entry
            kept_text = ", ".join(f"r0={r0}: kept {entry[f'kept@{r0}']:.2f} early {entry[f'early@{r0}']:.2f}"
                                  for r0 in args.thresholds)
            print(f"  {rel:19s} n={len(values):2d} median {entry['median']:.3f} [{entry['min']:.3f}, "
                  f"{entry['max']:.3f}]  {kept_text}")
        figures["forms"][form] = out
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(figures, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
