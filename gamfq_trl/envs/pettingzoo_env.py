"""The tasks as PettingZoo ``ParallelEnv``s (for torchrl's ``PettingZooWrapper``, GIFs, checks).

Training uses the faster :func:`gamfq_trl.envs.make_env`; this env shares its task configs
and placements, so both build the same worlds.
"""

from __future__ import annotations

from typing import Any

import magent2
import numpy as np
from magent2.environments.magent_env import magent_parallel_env

from .render import AnyGroupsRenderer
from .tasks import TaskConfig, make_task

__all__ = ["MAgentTaskParallelEnv", "make_pettingzoo_env"]


class MAgentTaskParallelEnv(magent_parallel_env):
    """A MAgent2 parallel env for one :class:`TaskConfig` (agents ``red_0``, ``blue_3``, ...).

    Differences from MAgent2's own envs: the placement comes from the task (seeded by
    ``seed``/``reset(seed=...)``), and the episode also ends when a group is wiped out.
    Food (Battle-Gathering) is an engine group without agents in the PettingZoo API.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "name": "gamfq_magent", "render_fps": 5}

    def __init__(self, task: TaskConfig, render_mode: str | None = None) -> None:
        self.task = task
        seed = task.seed if task.seed is not None else int(np.random.SeedSequence().entropy % 2**31)
        self._rng = np.random.default_rng(seed)
        world = magent2.GridWorld(task.build_config(seed), map_size=task.map_size)
        handles = world.get_handles()[: len(task.groups)]
        scale = task.reward_scale
        super().__init__(
            world,
            handles,
            list(task.groups),
            task.map_size,
            task.max_steps,
            [-scale, scale],
            False,
            False,
            render_mode,
        )

    def seed(self, seed: int | None = None) -> None:
        """Reseed the engine and the placement RNG."""
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % 2**31)
        self.env.set_seed(int(seed))
        self._rng = np.random.default_rng(seed)

    def generate_map(self) -> None:
        """Place the agents (and food) of the task; called by ``reset``."""
        for handle, pos in zip(self.env.get_handles(), self.task.placement(self._rng)):
            self.env.add_agents(handle, method="custom", pos=pos)

    def step(self, all_actions: dict[str, int]) -> tuple[dict, dict, dict, dict, dict]:
        """PettingZoo step; all remaining agents terminate once a group is wiped out."""
        obs, rew, term, trunc, info = super().step(all_actions)
        if self.agents and min(self.team_sizes) == 0:
            for a in self.agents:
                term[a] = True
            self.agents = []
        return obs, rew, term, trunc, info

    def render(self) -> Any:
        """``rgb_array`` frame (H, W, 3) uint8, or draws on screen for ``human``."""
        if self.render_mode is None:
            return None
        if self._renderer is None:
            self._renderer = AnyGroupsRenderer(self.env, self.map_size, self.render_mode)
        return self._renderer.render(self.render_mode)


def make_pettingzoo_env(
    task: str | TaskConfig = "battle", render_mode: str | None = None, **overrides: Any
) -> MAgentTaskParallelEnv:
    """The PettingZoo ``ParallelEnv`` of ``task`` with option ``overrides``.

    ``num_envs``, ``max_neighbors``, ``neighborhood``, ``radius`` and ``view_grid`` do not
    apply here (observations are MAgent2's own view grids, in MAgent2's channel order: the
    other groups follow the observer cyclically, so on Battle-Gathering blue sees ``blue,
    food, red``; :class:`~gamfq_trl.envs.batched.MAgentBatchedEnv` puts every team in the
    order ``itself, the other team, food``, see
    :func:`~gamfq_trl.envs.batched.view_channel_order`).

    Example:
        >>> env = make_pettingzoo_env("battle", seed=0, render_mode="rgb_array")
        >>> obs, info = env.reset(seed=0)
        >>> len(env.agents), obs["red_0"].shape
        (50, (13, 13, 5))
        >>> env.render().shape
        (240, 224, 3)
    """
    return MAgentTaskParallelEnv(make_task(task, **overrides), render_mode=render_mode)
