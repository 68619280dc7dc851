"""The views of a learner among frozen peers, all built on one step pipeline
(:mod:`~ipd_zoo.envs.pipeline`) and one info packer (:mod:`~ipd_zoo.envs.infos`):

* :mod:`~ipd_zoo.envs.parallel` - the PettingZoo ``ParallelEnv`` (:func:`parallel_env`), also
  learner-only (``peers_as_agents=False``);
* :mod:`~ipd_zoo.envs.aec` - the native AEC env (:func:`env`), peers' turns first;
* :mod:`~ipd_zoo.envs.learner` - a single-agent Gymnasium env (:func:`learner_env`), registered
  as ``ipd_zoo/<task id>`` (:mod:`~ipd_zoo.envs.registration`);
* :mod:`~ipd_zoo.envs.vector` - the batched ``gymnasium.vector.VectorEnv`` trainers use, with
  :mod:`~ipd_zoo.envs.split_vector` to share task copies over processes.

The task itself is built by :func:`ipd_zoo.tasks.make_task`, below the peers; the single-task
views step it through :mod:`~ipd_zoo.envs.fast_task` and the vector envs, without the task's
per-step info (``keep_task_info=False``), through :mod:`~ipd_zoo.envs.fast_locomotion` (the same
numbers as the task's own step, faster).
"""

from .aec import SocialInfluenceAECEnv, env
from .learner import LearnerEnv, learner_env
from .parallel import LEARNER, SocialInfluenceEnv, paired_action_space, parallel_env
from .learner_action import EXECUTED
from .pipeline import StepPipeline, StepResult
from .registration import register_all, register_learner_env
from .split_vector import SplitVectorEnv
from .vector import SocialInfluenceVectorEnv, make_vector_task

register_all()

__all__ = [
    "EXECUTED",
    "LEARNER",
    "LearnerEnv",
    "SocialInfluenceAECEnv",
    "SocialInfluenceEnv",
    "SocialInfluenceVectorEnv",
    "SplitVectorEnv",
    "StepPipeline",
    "StepResult",
    "env",
    "learner_env",
    "make_vector_task",
    "paired_action_space",
    "parallel_env",
    "register_learner_env",
]
