"""How MAgent2 numbers its discrete actions (measured on ``magent2`` 0.3.4).

Positions are grid ``(x, y)`` as returned by ``GridWorld.get_pos``; for an agent wider than
one cell (a 2x2 predator) the position is its *anchor*, the top-left cell, and the body
covers ``x .. x + w - 1``, ``y .. y + w - 1``.

* Actions ``0 .. n_moves - 1`` are moves by ``(dx, dy)`` over all offsets with
  ``dx**2 + dy**2 <= speed**2``, sorted by ``dy`` then ``dx``. Speed 2 ('small' agents and
  predators) gives 13 moves (action 6 is ``(0, 0)``, stay); speed 2.5 (prey) gives 21 moves
  (action 10 is stay) and no attack.
* Actions ``n_moves ..`` are attacks on the cells, outside the body, whose centres lie
  within the attack radius of the body's centre, sorted by ``dy`` then ``dx``. Offsets are
  relative to the anchor. Radius 1.5 on a 1x1 agent: the 8 surrounding cells; radius 2 on a
  2x2 predator: the 8 cells edge-adjacent to the block (not its diagonal corners).

The tables below are computed by these rules and checked against a live ``GridWorld`` in
``tests/test_opponents.py``.
"""

from __future__ import annotations

__all__ = [
    "PREDATOR_ATTACKS",
    "PREY_MOVES",
    "ROLE_TABLES",
    "SMALL_ATTACKS",
    "SMALL_MOVES",
    "ActionTable",
    "action_table",
    "attack_offsets",
    "move_offsets",
]

from typing import NamedTuple

Offset = tuple[int, int]


def move_offsets(speed: float) -> list[Offset]:
    """Move offsets ``(dx, dy)`` in MAgent2 action order for an agent of ``speed``.

    >>> move_offsets(2)[:3]
    [(0, -2), (-1, -1), (0, -1)]
    """
    r = int(speed)
    cells = [
        (dx, dy)
        for dy in range(-r, r + 1)
        for dx in range(-r, r + 1)
        if dx * dx + dy * dy <= speed * speed
    ]
    return sorted(cells, key=lambda c: (c[1], c[0]))


def attack_offsets(radius: float, width: int = 1) -> list[Offset]:
    """Attack target offsets from the anchor, in MAgent2 action order (after the moves).

    >>> attack_offsets(1.5)[:3]
    [(-1, -1), (0, -1), (1, -1)]
    """
    if radius <= 0:
        return []
    c = (width - 1) / 2.0
    r = int(radius + c) + 1
    cells = []
    for dy in range(-r, r + width):
        for dx in range(-r, r + width):
            inside = 0 <= dx < width and 0 <= dy < width
            if not inside and (dx - c) ** 2 + (dy - c) ** 2 <= radius * radius:
                cells.append((dx, dy))
    return sorted(cells, key=lambda o: (o[1], o[0]))


class ActionTable(NamedTuple):
    """The action layout of one agent type."""

    moves: list[Offset]
    attacks: list[Offset]
    width: int

    @property
    def n_actions(self) -> int:
        """Total number of actions (moves then attacks)."""
        return len(self.moves) + len(self.attacks)

    @property
    def stay(self) -> int:
        """Index of the ``(0, 0)`` move."""
        return self.moves.index((0, 0))

    @property
    def attack_base(self) -> int:
        """Index of the first attack action."""
        return len(self.moves)


SMALL_MOVES = move_offsets(2)
"""13 moves of a speed-2 agent (battle agents, predators)."""
PREY_MOVES = move_offsets(2.5)
"""21 moves of a speed-2.5 prey."""
SMALL_ATTACKS = attack_offsets(1.5, 1)
"""8 attacks of a 1x1 agent with attack radius 1.5."""
PREDATOR_ATTACKS = attack_offsets(2, 2)
"""8 attacks of a 2x2 predator with attack radius 2, relative to its anchor."""

ROLE_TABLES: dict[str, ActionTable] = {
    "small": ActionTable(SMALL_MOVES, SMALL_ATTACKS, 1),
    "predator": ActionTable(SMALL_MOVES, PREDATOR_ATTACKS, 2),
    "prey": ActionTable(PREY_MOVES, [], 1),
}
"""Action tables of the three agent types used by this project's tasks."""


def action_table(role: str) -> ActionTable:
    """The :class:`ActionTable` of ``role`` (``"small"``, ``"predator"`` or ``"prey"``)."""
    try:
        return ROLE_TABLES[role]
    except KeyError:
        raise ValueError(f"unknown role {role!r}; expected one of {list(ROLE_TABLES)}") from None
