"""MAgent2 environments of the three tasks: a fast batched TorchRL env and a PettingZoo env.

Example:
    >>> from gamfq_trl.envs import make_env, group_names
    >>> env = make_env("predator_prey", num_envs=2, seed=0)
    >>> group_names("predator_prey")
    ('predator', 'prey')
"""

from __future__ import annotations

from .batched import MAgentBatchedEnv, make_env
from .pettingzoo_env import MAgentTaskParallelEnv, make_pettingzoo_env
from .tasks import (
    TASKS,
    BattleConfig,
    BattleGatheringConfig,
    PredatorPreyConfig,
    TaskConfig,
    group_names,
    make_task,
)

__all__ = [
    "TASKS",
    "BattleConfig",
    "BattleGatheringConfig",
    "MAgentBatchedEnv",
    "MAgentTaskParallelEnv",
    "PredatorPreyConfig",
    "TaskConfig",
    "group_names",
    "make_env",
    "make_pettingzoo_env",
    "make_task",
]
