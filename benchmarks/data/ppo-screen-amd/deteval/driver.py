"""Issue 18 probe: does a deterministic policy that falls at 300k do better at earlier iterations?
Run (2026-12-19, frozen copy of e2906a1, PYTHONPATH at it): python driver.py --seed 3 --indices 0,1 --out /work/runs/evalgap/s3 (and --seed 2 --indices 0,1,...; stopped after 2001)
Trains member indices of a PPO population (seed*1000+index, as the CLI) and, every N iterations,
evaluates the current mean action for 3 episodes; writes <out>/deteval.csv."""
import argparse, csv, json, sys
from agents.training.config import PopulationConfig
from agents.training.run import PopulationRun
from agents.evaluation.rollouts import evaluate_policy

p = argparse.ArgumentParser()
p.add_argument('--seed', type=int, required=True); p.add_argument('--indices', required=True)
p.add_argument('--out', required=True); p.add_argument('--every', type=int, default=5)
p.add_argument('--timesteps', type=int, default=300000)
a = p.parse_args()
idx = [int(x) for x in a.indices.split(',')]
cfg = PopulationConfig(env='Hopper-v5', method='ppo', members=max(idx) + 1, seed=a.seed, timesteps=a.timesteps,
                       select='last', out=a.out, progress=False)
run = PopulationRun(cfg)
f = open(f'{a.out}/deteval.csv', 'a', newline='')
w = csv.writer(f)
orig = run.make_learner
def make_learner(envs, seed, plain=False):
    learner = orig(envs, seed, plain=plain)
    step = learner.train_iteration
    def train_iteration():
        m = step()
        if learner.iteration % a.every == 0 or learner.iteration == learner.num_iterations:
            ev = evaluate_policy(learner.freeze(), 'Hopper-v5', 3, seed=12345)
            w.writerow([seed, learner.iteration, m['global_step'], round(m['episode_return_mean'], 1),
                        round(float(ev.returns.mean()), 1), round(float(ev.lengths.mean()), 1)]); f.flush()
        return m
    learner.train_iteration = train_iteration
    return learner
run.make_learner = make_learner
for i in idx:
    run.train_member(i, f'member_{i:03d}')
print(json.dumps([(m['seed'], round(m['final_return'])) for m in run.summarise()['members']]))
