"""The environment side runs on numpy, gymnasium, pettingzoo and threadpoolctl alone (torch, tqdm, matplotlib are extras)."""

from __future__ import annotations

import subprocess
import sys

PROBE = """
import sys
for name in ("torch", "tqdm", "matplotlib", "tensorboard", "ray"):
    sys.modules[name] = None  # importing any of them now raises ImportError
import numpy as np
import ipd_zoo
peer = ipd_zoo.FrozenMLP((np.ones((11, 3)) * 0.1,), (np.zeros(3),), ("tanh",))
par = ipd_zoo.parallel_env("Hopper-v5", [peer], threshold=0.5, learner_policy="executed")
par.reset(seed=0)
par.step({"learner": np.zeros(3)})
vec = ipd_zoo.SocialInfluenceVectorEnv(ipd_zoo.make_vector_task("Hopper-v5", 2), [peer], threshold=0.5)
vec.reset(seed=0)
vec.step(np.zeros((2, 3)), np.zeros((2, 3)))
print("ok")
"""


def test_the_environment_side_needs_no_training_dependencies():
    done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"
