"""First N iterations of default PPO for given member seeds (no eval): early normaliser/advantage stats."""
import sys, json, csv, numpy as np
sys.path.insert(0, '/work/e-runs/code')
from agents.training.config import PopulationConfig
from agents.training.run import PopulationRun
from agents import ppo as ppo_mod
seeds = [int(x) for x in sys.argv[1].split(',')]; N = int(sys.argv[2]); outp = sys.argv[3]
cfg = PopulationConfig(env='Hopper-v5', method='ppo', members=1, seed=0, timesteps=300000, select='last',
                       out='/work/e-runs/early-tmp', progress=False)
run = PopulationRun(cfg)
f = open(outp, 'w', newline=''); w = None
for s in seeds:
    envs = run.make_envs([]); L = run.make_learner(envs, s)
    for it in range(N):
        lr, clip = L._anneal(); b = L.collect(); c = L.cfg
        adv = ppo_mod._gae(b.rewards, b.values, b.dones, b.last_value, c.gamma, c.gae_lambda)
        row = {'seed': s, 'it': it + 1, 'ep_len': np.mean(b.episode_lengths) if b.episode_lengths else np.nan,
               'ep_ret': np.mean(b.episode_returns) if b.episode_returns else np.nan,
               'adv_std': adv.std(), 'adv_mean': adv.mean(), 'rew_scale': float(np.sqrt(L.reward_scalers[0].rms.var)),
               'obs_clipfrac': float((np.abs(b.obs) >= 10 - 1e-6).mean())}
        sd = L.obs_rms.std()
        row.update({f'obs_std{i}': sd[i] for i in range(len(sd))})
        row.update({f'obs_mean{i}': L.obs_rms.mean[i] for i in range(len(sd))})
        L.update(b, clip); L.iteration += 1
        row.update({f'log_std{i}': float(v) for i, v in enumerate(L.agent.log_std_np)})
        mean = L.agent.actor_np(b.obs.reshape(-1, b.obs.shape[-1]))
        row.update({f'act_mean{i}': float(mean[:, i].mean()) for i in range(mean.shape[1])})
        if w is None: w = csv.DictWriter(f, fieldnames=list(row)); w.writeheader()
        w.writerow(row); f.flush()
    envs.close()
