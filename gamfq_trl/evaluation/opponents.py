"""Fixed opponents as TensorDict policies over the env contract (docs/data_layout.md).

A ladder of three, weakest first: :class:`RandomPolicy`, :class:`ChaserPolicy` (attack an
edge-adjacent enemy, else one step towards the nearest; prey one step away from the nearest
predator) and :class:`ScriptedPolicy` (attacks on every attack cell, full-speed moves with a
look-ahead to the attack cells, unsticking and wall-aware fleeing). :func:`make_opponent`
builds them by name (:data:`OPPONENTS`).

The scripted ones read the group tensors ``(g, "position")`` (int64 ``[B, n, 2]`` grid
``(x, y)``, -1 when dead) and ``(g, "mask")`` (bool ``[B, n]``) and write
``(group, "action")`` (int64 ``[B, n]``). Any leading batch shape works (``[]`` or ``[B]``).

>>> policy = ScriptedPolicy("battle", "red")          # doctest: +SKIP
>>> td = policy(td)                                    # doctest: +SKIP
>>> td["red", "action"].shape                          # doctest: +SKIP
torch.Size([num_envs, 25])
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .actions import ActionTable, action_table
from .attacks import covered_attack_cells, env_action_table

__all__ = [
    "OPPONENTS",
    "TASK_GROUPS",
    "ChaserPolicy",
    "RandomPolicy",
    "ScriptedPolicy",
    "block_distance",
    "block_gap",
    "make_opponent",
]

OPPONENTS = ("random", "chaser", "scripted")
"""Names of the fixed opponents, weakest first."""

TASK_GROUPS: dict[str, tuple[str, str]] = {
    "battle": ("red", "blue"),
    "battle_gathering": ("red", "blue"),
    "predator_prey": ("predator", "prey"),
}
"""The two groups of each task, in env order."""


class RandomPolicy(TensorDictModuleBase):
    """Uniformly random actions in ``[0, n_actions)`` for every agent of ``group``.

    Every MAgent2 action is always legal (an impossible move just leaves the agent in
    place), so this is the uniform-random team of the paper's comparisons.

    >>> policy = RandomPolicy("blue", 21, torch.Generator().manual_seed(0))  # doctest: +SKIP
    """

    def __init__(
        self, group: str, n_actions: int = 21, generator: torch.Generator | None = None
    ) -> None:
        super().__init__()
        self.group = group
        self.n_actions = int(n_actions)
        self.generator = generator
        self.in_keys = [(group, "mask")]
        self.out_keys = [(group, "action")]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write random ``(group, "action")`` shaped like ``(group, "mask")``."""
        mask = tensordict.get((self.group, "mask"))
        action = torch.randint(
            0, self.n_actions, mask.shape, generator=self.generator, device=mask.device
        )
        tensordict.set((self.group, "action"), action)
        return tensordict


def block_distance(anchor: torch.Tensor, width: int, point: torch.Tensor) -> torch.Tensor:
    """Euclidean distance from ``point`` to the ``width`` x ``width`` block at ``anchor``.

    Shapes broadcast; the last dim is ``(x, y)``. Zero when the point is inside the block.
    """
    lo = anchor.float()
    hi = lo + (width - 1)
    p = point.float()
    gap = torch.clamp(lo - p, min=0) + torch.clamp(p - hi, min=0)
    return gap.norm(dim=-1)


def block_gap(a: torch.Tensor, wa: int, b: torch.Tensor, wb: int) -> torch.Tensor:
    """Euclidean gap between the ``wa``-block at ``a`` and the ``wb``-block at ``b`` (zero
    when they touch or overlap). Shapes broadcast; the last dim is ``(x, y)``."""
    lo, elo = a.float(), b.float()
    sep = torch.clamp(elo - (lo + wa - 1), min=0) + torch.clamp(lo - (elo + wb - 1), min=0)
    return sep.norm(dim=-1)


def _overlap(a: torch.Tensor, wa: int, b: torch.Tensor, wb: int) -> torch.Tensor:
    """Whether the ``wa``-block at ``a`` and the ``wb``-block at ``b`` share a cell."""
    return ((a <= b + (wb - 1)) & (b <= a + (wa - 1))).all(dim=-1)


_STEP_LIMIT = {"any": None, "king": (1, 2), "rook": (1, 1)}
"""``step`` option: ``None`` (every move) or the largest ``max(|dx|, |dy|)`` and
``|dx| + |dy|`` of the moves it keeps."""


def _step_allowed(moves: torch.Tensor, step: str) -> torch.Tensor:
    """Which of ``moves`` (``[nm, 2]`` offsets) the ``step`` option keeps (bool ``[nm]``)."""
    limit = _STEP_LIMIT[step]
    if limit is None:
        return torch.ones(moves.shape[0], dtype=torch.bool)
    cheb, manhattan = limit
    a = moves.abs()
    return (a.amax(-1) <= cheb) & (a.sum(-1) <= manhattan)


def _edge_cells(attacks: torch.Tensor, width: int) -> torch.Tensor:
    """Which attack offsets (``[na, 2]`` from the anchor) share an edge with the ``width``-block
    at the anchor (bool ``[na]``)."""
    inside = (attacks >= 0) & (attacks < width)  # [na, 2]
    beside = (attacks == -1) | (attacks == width)
    return (inside[:, 0] & beside[:, 1]) | (beside[:, 0] & inside[:, 1])


class ScriptedPolicy(TensorDictModuleBase):
    """A simple hand-written team for ``task``, playing ``group``.

    * Battle tasks (``battle``, ``battle_gathering``): attack an enemy on one of the attack
      cells if any (the first in action order), else take the move that brings the nearest
      enemy closest to one of the attack cells (``approach="reach"``; with
      ``approach="body"`` the move that brings the bodies closest).
    * ``predator_prey``, group ``predator``: the same against prey, with the 2x2 predator's
      attack cells (relative to its anchor).
    * ``predator_prey``, group ``prey``: take the move that maximises the distance to the
      closest predator (ties go to the move furthest from the walls, weighted by
      ``wall_weight``; 0 drops the wall term).

    Moves that leave the playable interior ``1 .. map_size - 2`` or land on the target are
    never chosen; remaining ties are broken at random (``generator``) when ``tie_noise > 0``,
    else go to the first in action order. Dead agents and agents with no living enemy stay
    in place.

    ``step`` limits the candidate moves: ``"any"`` (default) every move of the table,
    ``"king"`` the 8 single-cell steps (orthogonal and diagonal) and stay, ``"rook"`` the 4
    orthogonal single-cell steps and stay. ``attack_cells="edge"`` limits the attacks to the
    attack cells sharing an edge with the body (a 1x1 agent's 4 neighbours; all 8 of a 2x2
    predator's); ``"all"`` (default) uses every attack cell.

    With ``unstick`` (default) the policy remembers the positions of the previous call: an
    attacker whose move left it in place attacks the cell towards its target unless a
    teammate is there (so it chews through obstacles such as Battle-Gathering food), else it
    takes a random move. This state lasts one step; :meth:`reset_state` clears it (a world
    reset only makes the first step's memory stale).

    The action layout defaults to the task's reference agent types (1x1 speed 2 attack 1.5;
    predator 2x2 speed 2 attack 2; prey speed 2.5). Pass ``table`` / ``enemy_width`` for other
    types, or build from an env with :meth:`from_env`.

    >>> policy = ScriptedPolicy("predator_prey", "prey", map_size=28)  # doctest: +SKIP
    """

    def __init__(
        self,
        task: str,
        group: str,
        map_size: int = 28,
        generator: torch.Generator | None = None,
        tie_noise: float = 1e-3,
        table: ActionTable | None = None,
        enemy_width: int | None = None,
        unstick: bool = True,
        approach: str = "reach",
        wall_weight: float = 0.01,
        step: str = "any",
        attack_cells: str = "all",
    ) -> None:
        super().__init__()
        if approach not in ("reach", "body"):
            raise ValueError(f"approach must be 'reach' or 'body', got {approach!r}")
        if step not in _STEP_LIMIT:
            raise ValueError(f"step must be one of {list(_STEP_LIMIT)}, got {step!r}")
        if attack_cells not in ("all", "edge"):
            raise ValueError(f"attack_cells must be 'all' or 'edge', got {attack_cells!r}")
        if task not in TASK_GROUPS:
            raise ValueError(f"unknown task {task!r}; expected one of {list(TASK_GROUPS)}")
        groups = TASK_GROUPS[task]
        if group not in groups:
            raise ValueError(f"group {group!r} is not in task {task!r} (groups {groups})")
        self.task = task
        self.group = group
        self.enemy = groups[1] if group == groups[0] else groups[0]
        self.role = group if task == "predator_prey" else "small"
        enemy_role = self.enemy if task == "predator_prey" else "small"
        self.table: ActionTable = table if table is not None else action_table(self.role)
        self.enemy_width = int(
            enemy_width if enemy_width is not None else action_table(enemy_role).width
        )
        self.map_size = int(map_size)
        self.generator = generator
        self.tie_noise = float(tie_noise)
        self.unstick = bool(unstick)
        self.approach = approach
        self.wall_weight = float(wall_weight)
        self.step = step
        self.attack_cells = attack_cells
        self._prev: tuple[torch.Tensor, torch.Tensor] | None = None
        self.register_buffer("_moves", torch.tensor(self.table.moves, dtype=torch.int64))
        self.register_buffer("_allowed", _step_allowed(self._moves, step))
        attacks = torch.tensor(self.table.attacks, dtype=torch.int64).reshape(-1, 2)
        self.register_buffer("_attacks", attacks)
        edge = _edge_cells(attacks, self.table.width)
        self.register_buffer(
            "_attack_ok", edge if attack_cells == "edge" else torch.ones_like(edge)
        )
        self.in_keys = [
            (group, "position"),
            (group, "mask"),
            (self.enemy, "position"),
            (self.enemy, "mask"),
        ]
        self.out_keys = [(group, "action")]

    @classmethod
    def from_env(
        cls, env: Any, group: str, generator: torch.Generator | None = None, **kwargs: Any
    ) -> ScriptedPolicy:
        """Build for ``group`` of a ``gamfq_trl.envs.make_env`` env, reading its task options
        (map size, agent sizes, speeds, attack ranges) and checking the action count."""
        table, _, enemy_width = env_action_table(env, group)
        return cls(
            env.task.name,
            group,
            map_size=env.task.map_size,
            generator=generator,
            table=table,
            enemy_width=enemy_width,
            **kwargs,
        )

    def reset_state(self) -> None:
        """Forget the previous positions used by ``unstick``."""
        self._prev = None

    # ----------------------------------------------------------------- helpers
    def _in_bounds(self, anchor: torch.Tensor) -> torch.Tensor:
        """Whether a body anchored at ``anchor`` lies inside the playable interior."""
        hi = self.map_size - 1 - self.table.width
        return ((anchor >= 1) & (anchor <= hi)).all(dim=-1)

    def _noise(self, shape: torch.Size, device: torch.device) -> torch.Tensor:
        if self.tie_noise <= 0:
            return torch.zeros(shape, device=device)
        return self.tie_noise * torch.rand(shape, generator=self.generator, device=device)

    def _chase(
        self, pos: torch.Tensor, epos: torch.Tensor, emask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Actions ``[B, n]`` of attackers (battle agents, predators), with whether each
        agent attacks an enemy ``[B, n]`` and its target's anchor ``[B, n, 1, 2]``."""
        moves, attacks = self._moves, self._attacks
        w, we = self.table.width, self.enemy_width
        has_attacks = attacks.shape[0] > 0
        if has_attacks:
            # attack if an enemy's body covers an attack cell
            hit = covered_attack_cells(pos, attacks, epos, emask, we) & self._attack_ok
            can_hit = hit.any(-1)
            attack = self.table.attack_base + hit.float().argmax(-1)
        # otherwise move towards the nearest enemy
        dist = block_gap(pos[:, :, None, :], w, epos[:, None, :, :], we)  # [B, n, m]
        dist = dist.masked_fill(~emask[:, None, :], float("inf"))
        idx = dist.argmin(-1)[..., None, None].expand(-1, -1, 1, 2)
        target = epos[:, None].expand(-1, pos.shape[1], -1, -1).gather(2, idx)  # [B,n,1,2]
        new = pos[:, :, None, :] + moves[None, None]  # [B, n, nm, 2]
        if has_attacks and self.approach == "reach":
            reach = new[:, :, :, None, :] + attacks[None, None, None]  # [B, n, nm, na, 2]
            gap = block_distance(target[:, :, :, None], we, reach).amin(-1)  # [B, n, nm]
        else:
            gap = block_gap(new, w, target, we)  # [B, n, nm]
        blocked = _overlap(new, w, target, we)
        score = gap + self._noise(gap.shape, gap.device)
        barred = blocked | ~self._in_bounds(new) | ~self._allowed
        move = score.masked_fill(barred, float("inf")).argmin(-1)
        if not has_attacks:
            return move, torch.zeros_like(move, dtype=torch.bool), target
        return torch.where(can_hit, attack, move), can_hit, target

    def _unstick(
        self,
        action: torch.Tensor,
        pos: torch.Tensor,
        mask: torch.Tensor,
        can_hit: torch.Tensor,
        target: torch.Tensor,
    ) -> torch.Tensor:
        """Agents whose last move left them in place: attack the cell towards the target
        when no teammate is on it (an obstacle such as food), else take a random move."""
        prev = self._prev
        if prev is None or prev[0].shape != pos.shape or self._attacks.shape[0] == 0:
            return action
        prev_pos, prev_moved = prev
        stuck = prev_moved & (prev_pos == pos).all(-1) & mask & ~can_hit  # [B, n]
        if not bool(stuck.any()):
            return action
        w = self.table.width
        cells = pos[:, :, None, :] + self._attacks[None, None]  # [B, n, na, 2]
        k = block_distance(target, self.enemy_width, cells).argmin(-1)  # [B, n]
        cell = cells.gather(2, k[..., None, None].expand(-1, -1, 1, 2))  # [B, n, 1, 2]
        mate = _overlap(cell, 1, pos[:, None, :, :], w) & mask[:, None, :]  # [B, n, n]
        random_move = torch.randint(
            0, len(self.table.moves), action.shape, generator=self.generator, device=pos.device
        )
        fix = torch.where(mate.any(-1), random_move, self.table.attack_base + k)
        return torch.where(stuck, fix, action)

    def _flee(self, pos: torch.Tensor, epos: torch.Tensor, emask: torch.Tensor) -> torch.Tensor:
        """Actions ``[B, n]`` of prey: maximise the distance to the closest predator."""
        new = pos[:, :, None, :] + self._moves[None, None]  # [B, n, nm, 2]
        dist = block_distance(epos[:, None, None, :, :], self.enemy_width, new[:, :, :, None, :])
        dist = dist.masked_fill(~emask[:, None, None, :], float("inf")).amin(-1)  # [B, n, nm]
        wall = torch.minimum(new - 1, (self.map_size - 2) - new).amin(-1).clamp(max=3).float()
        score = dist + self.wall_weight * wall + self._noise(dist.shape, dist.device)
        barred = (dist == 0) | ~self._in_bounds(new) | ~self._allowed
        score = score.masked_fill(barred, -float("inf"))
        return score.argmax(-1)

    # ----------------------------------------------------------------- forward
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write ``(group, "action")`` from the positions and alive masks of both groups."""
        pos = tensordict.get((self.group, "position"))
        mask = tensordict.get((self.group, "mask"))
        epos = tensordict.get((self.enemy, "position"))
        emask = tensordict.get((self.enemy, "mask"))
        lead = mask.shape[:-1]
        n, m = mask.shape[-1], emask.shape[-1]
        pos, mask = pos.reshape(-1, n, 2).long(), mask.reshape(-1, n).bool()
        epos, emask = epos.reshape(-1, m, 2).long(), emask.reshape(-1, m).bool()
        emask = emask & (epos >= 0).all(-1)
        if self.role == "prey":
            action = self._flee(pos, epos, emask)
        else:
            action, can_hit, target = self._chase(pos, epos, emask)
            if self.unstick:
                action = self._unstick(action, pos, mask, can_hit, target)
        idle = ~mask | ~emask.any(-1, keepdim=True)
        action = action.masked_fill(idle, self.table.stay)
        moved = (action < self.table.attack_base) & (action != self.table.stay) & mask
        self._prev = (pos.clone(), moved)
        tensordict.set((self.group, "action"), action.reshape(*lead, n))
        return tensordict


class ChaserPolicy(ScriptedPolicy):
    """A plain chasing team, the rung between :class:`RandomPolicy` and
    :class:`ScriptedPolicy`.

    Attackers (battle agents, predators) attack an adjacent enemy, one covering an attack
    cell that shares an edge with the body (``attack_cells="edge"``: a battle agent's 4
    neighbours, not the diagonal ones; all 8 attack cells of a 2x2 predator), the first in
    action order; else they take the single-cell step (``step="king"``: the 8 unit moves)
    that most reduces the body-to-body distance to the nearest enemy. Prey take the
    single-cell step that most increases the distance to the closest predator. No look-ahead
    to the attack cells, no unsticking memory, no wall term and no tie noise: ties go to the
    first move in action order, so the team is deterministic.
    Moves out of the playable interior or onto the target are never chosen, as for
    :class:`ScriptedPolicy` (``generator`` is accepted for the same signature, unused).

    Measured on battle (greedy, sides swapped halfway, 100 rounds, seeds 0 and 1; README
    "Fixed opponents"): ``scripted`` beats it 100/100 and 99/100 (Wilson lower bounds 0.96,
    0.95), it beats ``random`` 100/100 twice; its attack accuracy is 100%. The edge-only
    attacks are what put it below ``scripted``: with all 8 attack cells the same single-step
    chaser beats ``scripted`` (36 of 40 rounds).

    >>> policy = ChaserPolicy("battle", "red")             # doctest: +SKIP
    """

    def __init__(
        self,
        task: str,
        group: str,
        map_size: int = 28,
        generator: torch.Generator | None = None,
        table: ActionTable | None = None,
        enemy_width: int | None = None,
        step: str = "king",
        attack_cells: str = "edge",
    ) -> None:
        super().__init__(
            task,
            group,
            map_size=map_size,
            generator=generator,
            tie_noise=0.0,
            table=table,
            enemy_width=enemy_width,
            unstick=False,
            approach="body",
            wall_weight=0.0,
            step=step,
            attack_cells=attack_cells,
        )


def make_opponent(
    kind: str,
    task: str,
    group: str,
    map_size: int = 28,
    n_actions: int = 21,
    generator: torch.Generator | None = None,
) -> TensorDictModuleBase:
    """Build a fixed opponent by name: ``"random"``, ``"chaser"`` or ``"scripted"``."""
    if kind == "random":
        return RandomPolicy(group, n_actions, generator)
    if kind == "chaser":
        return ChaserPolicy(task, group, map_size=map_size, generator=generator)
    if kind == "scripted":
        return ScriptedPolicy(task, group, map_size=map_size, generator=generator)
    raise ValueError(f"unknown opponent {kind!r}; use one of {list(OPPONENTS)}")
