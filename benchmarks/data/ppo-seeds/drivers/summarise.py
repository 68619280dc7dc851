import sys, json
sys.path.insert(0, '/work/e-runs/code')
from agents.training.config import PopulationConfig
from agents.training.run import PopulationRun
from agents.training.run_dir import write_json
out, seed, ppo = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3])
cfg = PopulationConfig(env='Hopper-v5', method='ppo', members=5, seed=seed, timesteps=300000, select='last', out=out, progress=False, ppo=ppo)
run = PopulationRun(cfg); s = run.summarise(); write_json(run.dir.summary, s)
print(json.dumps([(m['seed'], round(m['eval_return_mean'], 1), round(m['eval_return_std'], 1)) for m in s['members']]))
