"""The views of a learner among frozen peers: PettingZoo ParallelEnv and AEC env, a
single-agent Gymnasium env, and the batched vector env trainers use."""

from .learner import LearnerEnv, learner_env
from .parallel import LEARNER, SocialInfluenceEnv, env, parallel_env
from .split_vector import SplitVectorEnv
from .tasks import make_task
from .vector import SocialInfluenceVectorEnv, make_vector_task

__all__ = [
    "LEARNER",
    "LearnerEnv",
    "SocialInfluenceEnv",
    "SocialInfluenceVectorEnv",
    "SplitVectorEnv",
    "env",
    "learner_env",
    "make_task",
    "make_vector_task",
    "parallel_env",
]
