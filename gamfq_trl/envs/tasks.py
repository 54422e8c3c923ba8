"""Task definitions: MAgent2 configs and initial placements for the three benchmark tasks.

Each task is a dataclass (:class:`BattleConfig`, :class:`BattleGatheringConfig`,
:class:`PredatorPreyConfig`, all :class:`TaskConfig`) holding every option with the defaults
of ``/work/shared/reference/NOTES.md`` section 1. Construction validates the options, so a
bad value raises a one-line ``ValueError`` before any world is built.

Agent size: the paper text calls Multibattle agents 2x2, the reference code uses 1x1. We
default to 1x1 (``agent_size=1``) and let ``agent_size=2`` reproduce the paper's wording.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import magent2.gridworld as gw
import numpy as np

__all__ = [
    "TASKS",
    "BattleConfig",
    "BattleGatheringConfig",
    "PredatorPreyConfig",
    "TaskConfig",
    "group_names",
    "make_task",
]


@dataclass
class TaskConfig:
    """Options shared by every task; subclasses add agent counts and rewards.

    Attributes:
        map_size: side of the square map (the engine adds a wall border), >= 12.
        radius: neighbour / observation radius R (Manhattan distance < R); ``None`` keeps
            the task default (6; 7 for predators).
        max_steps: episode length before truncation.
        max_neighbors: K, the number of neighbour slots per agent.
        seed: base seed of the engine and of the placement RNG (``None``: random).
        num_envs: number of worlds stepped together (the env batch size).
        neighborhood: ``"team"`` (neighbour indices into the own group) or ``"all"``
            (indices into the concatenation of all groups).
        view_grid: also emit the MAgent2 view grid as ``(g, "view")``.
        minimap: add MAgent2's minimap channels to the view grid (one per group: a coarse
            density map of the whole battlefield scaled onto the view window), as MAgent's
            built-in battle configuration, which the MFQ/MFAC authors' code used, does. It
            tells an agent where the other team is when nobody is within R.
        slot_order: how the observation slots order entities at the same distance:
            ``"column"`` (by entity column for every observer: red sees teammates first, blue
            enemies first) or ``"ego"`` (from each observer's side: other groups, then the
            own group, then food); see :func:`gamfq_trl.envs.features.slot_ranks`.
        action_order: the order in which the groups' actions reach the engine each step,
            which decides contested moves (MAgent2 moves agents in that order):
            ``"group"`` (always group order, MAgent2's convention: red first) or
            ``"random"`` (the first group drawn anew each step, reproducibly per world).
    """

    name: ClassVar[str] = ""
    groups: ClassVar[tuple[str, ...]] = ()

    map_size: int = 28
    radius: int | None = None
    max_steps: int = 500
    max_neighbors: int = 20
    seed: int | None = None
    num_envs: int = 1
    neighborhood: str = "team"
    view_grid: bool = False
    minimap: bool = False
    slot_order: str = "column"
    action_order: str = "group"

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # rewards, hp, ranges...: NaN / inf never work
            value = getattr(self, f.name)
            if f.type in ("float", float) and (
                isinstance(value, bool) or not isinstance(value, (int, float))
            ):
                raise ValueError(f"{f.name}={value!r} is not allowed; expected a number")
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"{f.name}={value!r} is not allowed; expected a finite number")
        _check_int("map_size", self.map_size, 12, "an int >= 12")
        if self.radius is not None:
            _check_int("radius", self.radius, 1, "an int > 0 (or None for the task default)")
        _check_int("max_steps", self.max_steps, 1, "an int > 0")
        _check_int("max_neighbors", self.max_neighbors, 1, "an int > 0")
        _check_int("num_envs", self.num_envs, 1, "an int > 0")
        if self.neighborhood not in ("team", "all"):
            raise ValueError(
                f"neighborhood={self.neighborhood!r} is not allowed; use 'team' or 'all'"
            )
        if self.slot_order not in ("column", "ego"):
            raise ValueError(
                f"slot_order={self.slot_order!r} is not allowed; use 'column' or 'ego'"
            )
        if self.action_order not in ("group", "random"):
            raise ValueError(
                f"action_order={self.action_order!r} is not allowed; use 'group' or 'random'"
            )
        for g, n in self.group_sizes().items():
            _check_int(f"n_{g}", n, 1, "an int > 0")
        # Placement is deterministic given the rng, so a dry run validates the capacity.
        self.placement(np.random.default_rng(0))

    # -- per-task interface -----------------------------------------------------------
    def group_sizes(self) -> dict[str, int]:
        """Number of agents of each group, in group order."""
        raise NotImplementedError

    def group_radius(self, group: str) -> int:
        """Neighbour radius R of ``group``."""
        return self.radius if self.radius is not None else 6

    def agent_sizes(self) -> dict[str, int]:
        """Body side (cells) of each group's agents."""
        raise NotImplementedError

    @property
    def has_food(self) -> bool:
        """Whether the world holds a (non-acting) food group after the agent groups."""
        return False

    @property
    def reward_scale(self) -> float:
        """Divisor of the 'last reward' observation feature (the largest kill reward)."""
        raise NotImplementedError

    def group_reward_scale(self, group: str) -> float:
        """The largest event reward ``group``'s agents can receive (>= 1): the loss's
        default reward divisor for that group. Every group shares :attr:`reward_scale`
        unless a task's groups are paid on different scales (predator-prey)."""
        return self.reward_scale

    def build_config(self, seed: int | None = None) -> gw.Config:
        """The MAgent2 ``gridworld.Config``; groups are added in ``groups`` order, food last."""
        raise NotImplementedError

    def placement(self, rng: np.random.Generator) -> list[list[list[int]]]:
        """Initial ``[[x, y, 0], ...]`` per engine group (agent groups, then food if any)."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """All options as a plain dict (with ``task``), e.g. for logging."""
        return {"task": self.name, **dataclasses.asdict(self)}

    def _base_config(self, seed: int | None) -> gw.Config:
        cfg = gw.Config()
        cfg.set({"map_width": self.map_size, "map_height": self.map_size})
        cfg.set({"minimap_mode": bool(self.minimap), "embedding_size": 10})
        if seed is not None:
            cfg.set({"seed": int(seed)})
        return cfg


def _check_int(name: str, value: Any, low: int, allowed: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{name}={value!r} is not allowed; expected {allowed}")


def _block(n: int, size: int, x0: int, x1: int, y0: int, y1: int) -> list[list[int]] | None:
    """Square block of ``n`` bodies of side ``size`` inside [x0, x1) x [y0, y1), gap 1 then 0."""
    side = math.ceil(math.sqrt(n))
    for gap in (1, 0):
        step = size + gap
        extent = (side - 1) * step + size
        if extent <= x1 - x0 and extent <= y1 - y0:
            bx = x0 + (x1 - x0 - extent) // 2
            by = y0 + (y1 - y0 - extent) // 2
            cells = [[bx + i * step, by + j * step, 0] for i in range(side) for j in range(side)]
            return cells[:n]
    return None


@dataclass
class BattleConfig(TaskConfig):
    """Multibattle: ``n_red`` v ``n_blue`` in two blocks left/right (side random per episode).

    Example:
        >>> cfg = BattleConfig(map_size=28)
        >>> cfg.group_sizes()
        {'red': 25, 'blue': 25}
    """

    name: ClassVar[str] = "battle"
    groups: ClassVar[tuple[str, ...]] = ("red", "blue")

    n_red: int = 25
    n_blue: int = 25
    agent_size: int = 1
    hp: float = 10.0
    speed: float = 2.0
    view_range: float = 6.0
    attack_range: float = 1.5
    damage: float = 2.0
    step_recover: float = 0.1
    kill_reward: float = 200.0
    step_reward: float = -0.005
    dead_penalty: float = -0.1
    attack_penalty: float = -0.1
    attack_opponent_reward: float = 0.2

    def group_sizes(self) -> dict[str, int]:
        """Number of agents of each group."""
        return {"red": self.n_red, "blue": self.n_blue}

    def agent_sizes(self) -> dict[str, int]:
        """Body side of each group's agents."""
        return {"red": self.agent_size, "blue": self.agent_size}

    @property
    def reward_scale(self) -> float:
        """Divisor of the last-reward feature."""
        return max(abs(self.kill_reward), 1.0)

    def _agent_type(self) -> dict[str, Any]:
        return {
            "width": self.agent_size,
            "length": self.agent_size,
            "hp": self.hp,
            "speed": self.speed,
            "view_range": gw.CircleRange(self.view_range),
            "attack_range": gw.CircleRange(self.attack_range),
            "damage": self.damage,
            "kill_reward": self.kill_reward,
            "step_recover": self.step_recover,
            "step_reward": self.step_reward,
            "dead_penalty": self.dead_penalty,
            "attack_penalty": self.attack_penalty,
        }

    def build_config(self, seed: int | None = None) -> gw.Config:
        """MAgent2 config: one 'small' type, groups red and blue, attack-enemy shaping."""
        cfg = self._base_config(seed)
        small = cfg.register_agent_type("small", self._agent_type())
        g_red, g_blue = cfg.add_group(small), cfg.add_group(small)
        a = gw.AgentSymbol(g_red, index="any")
        b = gw.AgentSymbol(g_blue, index="any")
        cfg.add_reward_rule(gw.Event(a, "attack", b), receiver=a, value=self.attack_opponent_reward)
        cfg.add_reward_rule(gw.Event(b, "attack", a), receiver=b, value=self.attack_opponent_reward)
        return cfg

    def _team_blocks(self, rng: np.random.Generator) -> list[list[list[int]]]:
        m, s = self.map_size, self.agent_size
        mid = m // 2
        left_box, right_box = (1, mid - 1), (mid + 1, m - 1)
        blocks = []
        for g, n in self.group_sizes().items():
            pos = {}
            for side, (x0, x1) in (("l", left_box), ("r", right_box)):
                pos[side] = _block(n, s, x0, x1, 1, m - 1)
                if pos[side] is None:
                    raise ValueError(
                        f"n_{g}={n} is not allowed at map_size={m}: a block of {n} agents "
                        f"of size {s} does not fit in half of the map"
                    )
            blocks.append(pos)
        red_left = bool(rng.integers(2))
        order = ("l", "r") if red_left else ("r", "l")
        return [blocks[0][order[0]], blocks[1][order[1]]]

    def placement(self, rng: np.random.Generator) -> list[list[list[int]]]:
        """Two blocks (gap 1, or 0 when needed to fit), red left or right at random."""
        return self._team_blocks(rng)


@dataclass
class BattleGatheringConfig(BattleConfig):
    """Battle-Gathering: Multibattle plus food (hp 25, speed 0, kill reward 80).

    Food layout (ours, deterministic): a 'plus' logo of width 2 through the map centre whose
    arms stop short of the borders (half-length ``0.3 (map_size - 2)``: rows 6-21 at map 28),
    plus 2x2 squares on a lattice of step 3 with one-cell corridors between them; no food
    within one cell of an agent. The teams can always walk to each other around the logo's
    ends without eating food (test_food_leaves_teams_connected). Trimmed to ``n_food``
    cells, farthest squares from the centre first (223 at map 28, as in the reference).
    """

    name: ClassVar[str] = "battle_gathering"

    kill_reward: float = 5.0
    n_food: int = 223
    food_hp: float = 25.0
    food_kill_reward: float = 80.0
    attack_food_reward: float = 0.5

    def __post_init__(self) -> None:
        # an empty food group crashed the first reset; battle is the task without food
        _check_int("n_food", self.n_food, 1, "an int >= 1 (for no food use task=battle)")
        super().__post_init__()

    @property
    def has_food(self) -> bool:
        """Battle-Gathering holds food."""
        return True

    @property
    def reward_scale(self) -> float:
        """Divisor of the last-reward feature."""
        return max(abs(self.kill_reward), abs(self.food_kill_reward), 1.0)

    def build_config(self, seed: int | None = None) -> gw.Config:
        """Battle config plus a food group (added last) and attack-food shaping."""
        cfg = super().build_config(seed)
        food = cfg.register_agent_type(
            "food",
            {
                "width": 1,
                "length": 1,
                "hp": self.food_hp,
                "speed": 0,
                "view_range": gw.CircleRange(1),
                "attack_range": gw.CircleRange(0),
                "kill_reward": self.food_kill_reward,
            },
        )
        g_food = cfg.add_group(food)
        f = gw.AgentSymbol(g_food, index="any")
        for g in (0, 1):
            a = gw.AgentSymbol(g, index="any")
            cfg.add_reward_rule(gw.Event(a, "attack", f), receiver=a, value=self.attack_food_reward)
        return cfg

    def food_cells(self, occupied: set[tuple[int, int]]) -> list[list[int]]:
        """Deterministic food layout avoiding ``occupied`` cells and their 8 neighbours."""
        m = self.map_size
        c = m // 2
        blocked = set()
        for x, y in occupied:
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    blocked.add((x + dx, y + dy))
        cells: list[list[int]] = []
        seen: set[tuple[int, int]] = set()

        def add(x: int, y: int) -> None:
            if 0 < x < m - 1 and 0 < y < m - 1 and (x, y) not in blocked and (x, y) not in seen:
                seen.add((x, y))
                cells.append([x, y, 0])

        # structured block: a plus sign of width 2 through the centre; the arms stop short of
        # the borders, so the (left/right) teams can meet around its ends
        a = max(1, round(0.3 * (m - 2)))
        for t in range(c - a, c + a):
            for w in (-1, 0):
                add(c + w, t)
                add(t, c + w)
        # scattered 2x2 squares on a lattice of step 3 (one-cell corridors), nearest the
        # centre first so that trimming to n_food drops the outermost ones
        lattice = sorted(
            (abs(2 * x - 2 * c + 2) + abs(2 * y - 2 * c + 2), x, y)
            for x in range(1, m - 2, 3)
            for y in range(1, m - 2, 3)
        )
        for _, x, y in lattice:
            for dx in (0, 1):
                for dy in (0, 1):
                    add(x + dx, y + dy)
        return cells[: self.n_food]

    def placement(self, rng: np.random.Generator) -> list[list[list[int]]]:
        """Team blocks as in battle, then food."""
        teams = self._team_blocks(rng)
        s = self.agent_size
        occupied = {
            (x + i, y + j) for blk in teams for x, y, _ in blk for i in range(s) for j in range(s)
        }
        food = self.food_cells(occupied)
        if len(food) < self.n_food:
            raise ValueError(
                f"n_food={self.n_food} is not allowed at map_size={self.map_size}: "
                f"only {len(food)} food cells fit"
            )
        return [*teams, food]


@dataclass
class PredatorPreyConfig(TaskConfig):
    """Predator-Prey: 40 predators (2x2) v 20 prey (1x1), scattered at random per episode.

    Example:
        >>> PredatorPreyConfig().group_sizes()
        {'predator': 40, 'prey': 20}
    """

    name: ClassVar[str] = "predator_prey"
    groups: ClassVar[tuple[str, ...]] = ("predator", "prey")

    n_predator: int = 40
    n_prey: int = 20
    predator_size: int = 2
    predator_hp: float = 10.0
    predator_speed: float = 2.0
    predator_view: float = 7.0
    predator_attack_range: float = 2.0
    predator_damage: float = 2.0
    predator_kill_reward: float = 5.0
    predator_attack_penalty: float = -0.3
    prey_hp: float = 2.0
    prey_speed: float = 2.5
    prey_view: float = 6.0
    prey_kill_reward: float = 100.0
    prey_dead_penalty: float = -0.5
    attack_prey_reward: float = 1.0
    attacked_prey_penalty: float = -1.0

    def group_sizes(self) -> dict[str, int]:
        """Number of agents of each group."""
        return {"predator": self.n_predator, "prey": self.n_prey}

    def agent_sizes(self) -> dict[str, int]:
        """Body side of each group's agents."""
        return {"predator": self.predator_size, "prey": 1}

    def group_radius(self, group: str) -> int:
        """R: 7 for predators, 6 for prey unless ``radius`` overrides both."""
        if self.radius is not None:
            return self.radius
        return 7 if group == "predator" else 6

    @property
    def reward_scale(self) -> float:
        """Divisor of the last-reward feature."""
        return max(abs(self.prey_kill_reward), abs(self.predator_kill_reward), 1.0)

    def group_reward_scale(self, group: str) -> float:
        """Predators: a prey kill (100); prey: being hit or dying (1). One divisor for both
        (the kill) would leave the prey's rewards at 1/100 of the predators'."""
        if group == "prey":
            return max(abs(self.attacked_prey_penalty), abs(self.prey_dead_penalty), 1.0)
        return max(
            abs(self.prey_kill_reward),
            abs(self.attack_prey_reward),
            abs(self.predator_attack_penalty),
            1.0,
        )

    def build_config(self, seed: int | None = None) -> gw.Config:
        """MAgent2 config: predator and prey types, predator-hits-prey shaping."""
        cfg = self._base_config(seed)
        s = self.predator_size
        predator = cfg.register_agent_type(
            "predator",
            {
                "width": s,
                "length": s,
                "hp": self.predator_hp,
                "speed": self.predator_speed,
                "view_range": gw.CircleRange(self.predator_view),
                "attack_range": gw.CircleRange(self.predator_attack_range),
                "damage": self.predator_damage,
                "kill_reward": self.predator_kill_reward,
                "attack_penalty": self.predator_attack_penalty,
            },
        )
        prey = cfg.register_agent_type(
            "prey",
            {
                "width": 1,
                "length": 1,
                "hp": self.prey_hp,
                "speed": self.prey_speed,
                "view_range": gw.CircleRange(self.prey_view),
                "attack_range": gw.CircleRange(0),
                "kill_reward": self.prey_kill_reward,
                "dead_penalty": self.prey_dead_penalty,
            },
        )
        g_pred, g_prey = cfg.add_group(predator), cfg.add_group(prey)
        a = gw.AgentSymbol(g_pred, index="any")
        b = gw.AgentSymbol(g_prey, index="any")
        cfg.add_reward_rule(
            gw.Event(a, "attack", b),
            receiver=[a, b],
            value=[self.attack_prey_reward, self.attacked_prey_penalty],
        )
        return cfg

    def placement(self, rng: np.random.Generator) -> list[list[list[int]]]:
        """Predators on random lattice sites (step size+1), prey on random free cells."""
        m, s = self.map_size, self.predator_size
        step = s + 1
        sites = [(x, y) for x in range(1, m - s, step) for y in range(1, m - s, step)]
        if len(sites) < self.n_predator:
            raise ValueError(
                f"n_predator={self.n_predator} is not allowed at map_size={m}: "
                f"at most {len(sites)} predators fit"
            )
        pick = rng.choice(len(sites), size=self.n_predator, replace=False)
        pred = [[sites[i][0], sites[i][1], 0] for i in pick]
        used = {(x + i, y + j) for x, y, _ in pred for i in range(s) for j in range(s)}
        free = [(x, y) for x in range(1, m - 1) for y in range(1, m - 1) if (x, y) not in used]
        if len(free) < self.n_prey:
            raise ValueError(
                f"n_prey={self.n_prey} is not allowed at map_size={m}: "
                f"only {len(free)} free cells remain"
            )
        pick = rng.choice(len(free), size=self.n_prey, replace=False)
        prey = [[free[i][0], free[i][1], 0] for i in pick]
        return [pred, prey]


TASKS: dict[str, type[TaskConfig]] = {
    "battle": BattleConfig,
    "battle_gathering": BattleGatheringConfig,
    "predator_prey": PredatorPreyConfig,
}


def make_task(task: str | TaskConfig, **overrides: Any) -> TaskConfig:
    """Build (and validate) the config of ``task`` with ``overrides``.

    Example:
        >>> make_task("battle", map_size=45, n_red=81, n_blue=81).group_sizes()
        {'red': 81, 'blue': 81}
    """
    if isinstance(task, TaskConfig):
        return dataclasses.replace(task, **overrides) if overrides else task
    if task not in TASKS:
        raise ValueError(f"task={task!r} is not allowed; valid tasks: {', '.join(TASKS)}")
    cls = TASKS[task]
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(
            f"option(s) {', '.join(unknown)} not allowed for task={task!r}; "
            f"allowed: {', '.join(sorted(names))}"
        )
    return cls(**overrides)


def group_names(task: str | TaskConfig) -> tuple[str, ...]:
    """Agent group names of ``task`` (food is not a group).

    Example:
        >>> group_names("predator_prey")
        ('predator', 'prey')
    """
    if isinstance(task, TaskConfig):
        return task.groups
    if task not in TASKS:
        raise ValueError(f"task={task!r} is not allowed; valid tasks: {', '.join(TASKS)}")
    return TASKS[task].groups
