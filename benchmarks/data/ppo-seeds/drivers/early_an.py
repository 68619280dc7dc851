import pandas as pd, numpy as np
d=pd.read_csv('/work/e-runs/early.csv')
good={2000,2001,2002,3000,3001}
d['good']=d.seed.isin(good)
pd.set_option('display.width',250); pd.set_option('display.max_columns',80)
def auc(g,b): return np.mean([(x>y)+0.5*(x==y) for x in g for y in b])
for it in [1,3,6]:
    e=d[d.it==it]
    print('--- iteration',it)
    for c in [c for c in d.columns if c not in ('seed','it','good')]:
        g=e[e.good][c].values; b=e[~e.good][c].values
        if len(g) and len(b):
            a=auc(g,b)
            flag='  <==' if a>=0.88 or a<=0.12 else ''
            print(f'{c:12s} good {np.mean(g):9.4f} bad {np.mean(b):9.4f} AUC {a:.2f}{flag}')
