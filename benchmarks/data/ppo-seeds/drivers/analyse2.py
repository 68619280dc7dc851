import json, numpy as np, pandas as pd
base='benchmarks/data/sample-efficiency'
rows=[]
for run in ['default-s2','default-s3','1x2048-s2','1x2048-s3']:
    s=json.load(open(f'{base}/{run}/summary.json'))
    m=pd.read_csv(f'{base}/{run}/metrics.csv')
    for mem in s['members']:
        d=m[m.member==mem['index']].sort_values('global_step')
        rows.append((run,mem['seed'],mem['eval_return_mean'],d))
cols=['episode_return_mean','episode_length_mean','value_loss','entropy','approx_kl','clipfrac','explained_variance','policy_loss']
bins=[(0,10000),(10000,30000),(30000,60000),(60000,100000),(100000,150000),(150000,200000),(200000,250000),(250000,300000)]
def auc(g,b):
    g=np.array(g);b=np.array(b)
    return np.mean([(x>y)+0.5*(x==y) for x in g for y in b])
for subset in [('default-s2','default-s3'),('default-s2','default-s3','1x2048-s2','1x2048-s3')]:
    print('=== runs',subset)
    R=[r for r in rows if r[0] in subset]
    for c in cols:
        line=f'{c:22s}'
        for lo,hi in bins:
            g=[r[3][(r[3].global_step>lo)&(r[3].global_step<=hi)][c].mean() for r in R if r[2]>=1000]
            b=[r[3][(r[3].global_step>lo)&(r[3].global_step<=hi)][c].mean() for r in R if r[2]<1000]
            line+=f' | {np.mean(g):8.4g} {np.mean(b):8.4g} A{auc(g,b):.2f}'
        print(line)
    print('bins',bins)
