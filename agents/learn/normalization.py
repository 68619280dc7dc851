"""Running statistics for observation normalisation and reward scaling (numpy, vectorised)."""

from __future__ import annotations

import numpy as np

__all__ = ["RunningMeanStd", "RewardScaler"]


class RunningMeanStd:
    """Mean and variance of a stream of batches (parallel algorithm of Chan et al.).

    :param shape: shape of one sample.
    :param epsilon: initial pseudo-count, so the first batch does not divide by zero.
    """

    def __init__(self, shape: tuple[int, ...] = (), epsilon: float = 1e-4):
        self.mean = np.zeros(shape, dtype=np.float64)
        self.var = np.ones(shape, dtype=np.float64)
        self.count = float(epsilon)

    def update(self, batch: np.ndarray) -> None:
        batch = np.asarray(batch, dtype=np.float64)
        n = batch.shape[0]
        if n == 0:
            return
        b_mean = batch.mean(axis=0)
        b_var = batch.var(axis=0)
        delta = b_mean - self.mean
        total = self.count + n
        self.mean = self.mean + delta * (n / total)
        m2 = self.var * self.count + b_var * n + np.square(delta) * (self.count * n / total)
        self.var = m2 / total
        self.count = total

    def std(self, epsilon: float = 1e-8) -> np.ndarray:
        return np.sqrt(self.var + epsilon)

    def state_dict(self) -> dict:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count}

    def load_state_dict(self, state: dict) -> None:
        self.mean = np.array(state["mean"], dtype=np.float64)
        self.var = np.array(state["var"], dtype=np.float64)
        self.count = float(state["count"])


class RewardScaler:
    """Divide rewards by the running std of the discounted return (as Gymnasium's NormalizeReward).

    :param num_envs: number of parallel episodes.
    :param gamma: discount of the return whose scale is tracked.
    :param clip: bound on the scaled reward.
    """

    def __init__(self, num_envs: int, gamma: float, clip: float = 10.0, epsilon: float = 1e-8):
        self.returns = np.zeros(num_envs)
        self.rms = RunningMeanStd(())
        self.gamma = gamma
        self.clip = clip
        self.epsilon = epsilon

    def __call__(self, rewards: np.ndarray, dones: np.ndarray) -> np.ndarray:
        self.returns = self.returns * self.gamma + rewards
        self.rms.update(self.returns)
        scaled = np.clip(rewards / np.sqrt(self.rms.var + self.epsilon), -self.clip, self.clip)
        self.returns[dones] = 0.0
        return scaled

    def state_dict(self) -> dict:
        return {"returns": self.returns.copy(), "rms": self.rms.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.returns = np.array(state["returns"], dtype=np.float64)
        self.rms.load_state_dict(state["rms"])
