"""Train chosen member indices of a PPO population run (same seeds as the CLI: seed*1000+index),
with extra per-iteration diagnostics in <out>/diag.csv. Lives outside the git tree."""
import argparse, json, csv, sys, numpy as np
sys.path.insert(0, '/work/e-runs/code')
from agents.training.config import PopulationConfig
from agents.training.run import PopulationRun
from agents.training.run_dir import write_json
from agents import ppo as ppo_mod

p = argparse.ArgumentParser()
p.add_argument('--env', default='Hopper-v5'); p.add_argument('--seed', type=int, required=True)
p.add_argument('--indices', required=True); p.add_argument('--out', required=True)
p.add_argument('--timesteps', type=int, default=300000); p.add_argument('--ppo', default='{}')
a = p.parse_args()
idx = [int(x) for x in a.indices.split(',')]
cfg = PopulationConfig(env=a.env, method='ppo', members=max(5, max(idx) + 1), seed=a.seed, timesteps=a.timesteps,
                       select='last', out=a.out, progress=False, ppo=json.loads(a.ppo))
run = PopulationRun(cfg)
diag_f = open(f'{a.out}/diag.csv', 'a', newline=''); w = None
orig_make = run.make_learner
def make_learner(envs, seed):
    learner = orig_make(envs, seed)
    orig_update = learner.update
    def update(batch, clip):
        global w
        c = learner.cfg
        adv = ppo_mod._gae(batch.rewards, batch.values, batch.dones, batch.last_value, c.gamma, c.gae_lambda)
        ret = adv + batch.values
        row = {'seed': seed, 'iteration': learner.iteration + 1,
               'adv_std': float(adv.std()), 'adv_mean': float(adv.mean()), 'ret_mean': float(ret.mean()), 'ret_std': float(ret.std()),
               'rew_mean': float(batch.rewards.mean()), 'rew_scale_std': float(np.sqrt(learner.reward_scalers[0].rms.var)),
               'obs_std_min': float(learner.obs_rms.std().min()), 'obs_std_max': float(learner.obs_rms.std().max()),
               'obs_z_absmax': float(np.abs(batch.obs).max()), 'obs_clipfrac': float((np.abs(batch.obs) >= c.obs_clip - 1e-6).mean()),
               'act_mean_abs': float(np.abs(learner.agent.actor_np(batch.obs.reshape(-1, batch.obs.shape[-1]))).mean()),
               'act_outside': float((np.abs(batch.actions) > 1).mean())}
        out = orig_update(batch, clip)
        ls = learner.agent.log_std_np
        row.update({f'log_std{i}': float(v) for i, v in enumerate(ls)})
        if w is None:
            w = csv.DictWriter(diag_f, fieldnames=list(row)); w.writeheader()
        w.writerow(row); diag_f.flush()
        return out
    learner.update = update
    return learner
run.make_learner = make_learner
for i in idx:
    run.train_member(i, f'member_{i:03d}')
summary = run.summarise(); write_json(run.dir.summary, summary)
print(json.dumps([(m['seed'], round(m['eval_return_mean'])) for m in summary['members']]))
