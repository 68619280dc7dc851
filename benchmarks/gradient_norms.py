"""Which network's gradient the clip (``max_grad_norm``) scales by: the actor's or the critic's.

PPO clips the *global* norm of the actor's and the critic's gradients together. If the critic's
gradient dominated that norm early in training (large value errors), clipping would shrink the
actor's steps with it, and clipping the two networks separately would speed up early learning.
This trains plain PPO on the serial update path (the critic process off, so every minibatch step
goes through ``_clip_grad_norm`` on one flat gradient) and prints, every ``--every`` iterations, the
median over the iteration's minibatch steps of the actor's and the critic's gradient norms, the
clip's scale of the whole gradient, and the scale the actor's gradient alone would get.

    python benchmarks/gradient_norms.py --env Hopper-v5 --seed 0 --iterations 60
"""

from __future__ import annotations

import argparse
import math

import numpy as np

import agents.learn.ppo as ppo_module
from agents.learn.ppo import PPO, PPOConfig
from ipd_zoo import make_vector_task


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5", help="the task")
    parser.add_argument("--seed", type=int, default=0, help="PPO's seed")
    parser.add_argument("--iterations", type=int, default=60, help="iterations to train (2048 steps each)")
    parser.add_argument("--every", type=int, default=5, help="print every this many iterations")
    args = parser.parse_args()
    cfg = PPOConfig()
    envs = make_vector_task(args.env, cfg.num_envs, keep_task_info=False)
    # The budget only sets the learning rate's annealing: the defaults' 1M steps.
    ppo = PPO(envs, cfg, total_timesteps=488 * cfg.batch_size, seed=args.seed)
    critic = ppo.agent.critic_slice()
    norms: list[tuple[float, float]] = []
    clip = ppo_module._clip_grad_norm

    def recording_clip(grads: np.ndarray, max_norm: float) -> None:
        c = float(np.dot(grads[critic], grads[critic]))
        norms.append((math.sqrt(max(float(np.dot(grads, grads)) - c, 0.0)), math.sqrt(c)))
        clip(grads, max_norm)

    ppo_module._clip_grad_norm = recording_clip
    print("iteration  return  |g_actor|  |g_critic|  clip scale (both)  clip scale (actor alone)")
    try:
        for iteration in range(args.iterations):
            norms.clear()
            metrics = ppo.train_iteration()
            if iteration % args.every and iteration != args.iterations - 1:
                continue
            actor, critic_norm = np.asarray(norms).T
            both = np.minimum(1.0, cfg.max_grad_norm / (np.hypot(actor, critic_norm) + 1e-6))
            alone = np.minimum(1.0, cfg.max_grad_norm / (actor + 1e-6))
            print(f"{iteration:9d}  {metrics.get('episode_return_mean', float('nan')):6.0f}  {np.median(actor):9.3f}  "
                  f"{np.median(critic_norm):10.3f}  {np.median(both):17.3f}  {np.median(alone):24.3f}", flush=True)
    finally:
        ppo_module._clip_grad_norm = clip
        ppo.close()
        envs.close()


if __name__ == "__main__":
    main()
