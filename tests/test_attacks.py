"""Attack accuracy and reach use, counted from hand-made positions and actions."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch
from tensordict import TensorDict

from gamfq_trl.evaluation.actions import action_table
from gamfq_trl.evaluation.attacks import (
    AttackSpec,
    attack_counts,
    attack_rates,
    attack_value_gap,
    covered_attack_cells,
)
from gamfq_trl.training.episode_stats import EpisodeTracker
from gamfq_trl.training.train import _postfix

SMALL = action_table("small")
PRED = action_table("predator")


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _attack(table, offset: tuple[int, int]) -> int:
    return table.attack_base + table.attacks.index(offset)


def _td(group, enemy, pos, action, epos, alive=None, ealive=None) -> TensorDict:
    """One world: ``pos``/``action`` of ``group``, ``epos`` of ``enemy``; (-1, -1) is dead."""
    p, e = torch.tensor([pos]), torch.tensor([epos])
    mask = (p >= 0).all(-1) if alive is None else torch.tensor([alive])
    emask = (e >= 0).all(-1) if ealive is None else torch.tensor([ealive])
    return TensorDict(
        {
            (group, "position"): p,
            (group, "mask"): mask,
            (group, "action"): torch.tensor([action]),
            (enemy, "position"): e,
            (enemy, "mask"): emask,
        },
        [1],
    )


def _counts(td, spec) -> tuple[int, int, int]:
    return tuple(int(c.sum()) for c in attack_counts(td, spec))


def test_covered_cells_small_and_2x2() -> None:
    attacks = torch.tensor(SMALL.attacks)
    cov = covered_attack_cells(
        torch.tensor([[5, 5]]), attacks, torch.tensor([[6, 4]]), torch.tensor([True]), 1
    )
    assert cov.shape == (1, 8) and cov[0].tolist() == [a == (1, -1) for a in SMALL.attacks]
    # a 2x2 enemy anchored at (6, 3) covers (6..7, 3..4): only the (1, -1) attack cell
    cov = covered_attack_cells(
        torch.tensor([[5, 5]]), attacks, torch.tensor([[6, 3]]), torch.tensor([True]), 2
    )
    assert cov[0].tolist() == [a == (1, -1) for a in SMALL.attacks]
    # anchored at (6, 4): covers (6..7, 4..5): cells (1, -1) and (1, 0)
    cov = covered_attack_cells(
        torch.tensor([[5, 5]]), attacks, torch.tensor([[6, 4]]), torch.tensor([True]), 2
    )
    assert {a for a, c in zip(SMALL.attacks, cov[0].tolist(), strict=True) if c} == {
        (1, -1),
        (1, 0),
    }
    # a dead enemy covers nothing
    cov = covered_attack_cells(
        torch.tensor([[5, 5]]), attacks, torch.tensor([[6, 4]]), torch.tensor([False]), 1
    )
    assert not cov.any()


def test_hit_miss_and_reach_battle() -> None:
    spec = AttackSpec.from_table("red", SMALL, "blue", 1)
    hit = _attack(SMALL, (1, 0))
    miss = _attack(SMALL, (-1, 0))
    move = SMALL.moves.index((2, 0))
    # agent 0: enemy east, attacks it (hit); agent 1: enemy in reach, attacks an empty cell
    # (miss); agent 2: enemy in reach, moves; agent 3: no enemy near, attacks (miss);
    # agent 4: dead, "attacks" (ignored)
    td = _td(
        "red",
        "blue",
        [(10, 10), (20, 10), (10, 20), (3, 20), (-1, -1)],
        [hit, miss, move, hit, hit],
        [(11, 10), (21, 11), (11, 21)],
    )
    attacks, hits, reach = _counts(td, spec)
    assert (attacks, hits, reach) == (3, 1, 3)
    assert attack_rates(attacks, hits, reach) == {"attack_accuracy": 1 / 3, "reach_use": 1 / 3}


def test_dead_enemy_on_the_cell_is_a_miss() -> None:
    spec = AttackSpec.from_table("red", SMALL, "blue", 1)
    td = _td("red", "blue", [(10, 10)], [_attack(SMALL, (1, 0))], [(11, 10)], ealive=[False])
    assert _counts(td, spec) == (1, 0, 0)


def test_predator_edge_cells_not_corners() -> None:
    spec = AttackSpec.from_table("predator", PRED, "prey", 1)
    td = _td("predator", "prey", [(10, 10)], [_attack(PRED, (2, 0))], [(12, 10)])
    assert _counts(td, spec) == (1, 1, 1)
    td = _td("predator", "prey", [(10, 10)], [_attack(PRED, (2, 1))], [(12, 12)])  # corner
    assert _counts(td, spec) == (1, 0, 0)


def test_counts_keep_batch_shape() -> None:
    spec = AttackSpec.from_table("red", SMALL, "blue", 1)
    td = _td("red", "blue", [(10, 10)], [_attack(SMALL, (1, 0))], [(11, 10)])
    batch = td.expand(3, 1).clone()  # [B=3, T=1]
    batch["red", "mask"][1] = False
    counts = attack_counts(batch, spec)
    assert counts.attacks.shape == (3, 1)
    assert counts.hits.reshape(-1).tolist() == [1, 0, 1]


def test_rates_leave_out_empty_denominators() -> None:
    assert attack_rates(0, 0, 0) == {}
    assert attack_rates(4, 0, 0) == {"attack_accuracy": 0.0}


def _step(red_pos, red_action, blue_pos, done: bool) -> TensorDict:
    """One step of a [1]-world batch of the battle layout, with its "next" entries."""
    td = _td("red", "blue", red_pos, red_action, blue_pos)
    td["blue", "action"] = torch.zeros(1, len(blue_pos), dtype=torch.int64)
    nxt = TensorDict(
        {
            "done": torch.tensor([[done]]),
            ("red", "reward"): torch.zeros(1, len(red_pos), 1),
            ("blue", "reward"): torch.zeros(1, len(blue_pos), 1),
            ("red", "mask"): torch.ones(1, len(red_pos), dtype=torch.bool),
            ("blue", "mask"): torch.ones(1, len(blue_pos), dtype=torch.bool),
        },
        [1],
    )
    td["next"] = nxt
    return td


def test_episode_tracker_accumulates_until_done() -> None:
    specs = {"red": AttackSpec.from_table("red", SMALL, "blue", 1)}
    tracker = EpisodeTracker(("red", "blue"), {"red": 1, "blue": 1}, 1, specs)
    hit, miss = _attack(SMALL, (1, 0)), _attack(SMALL, (0, 1))
    move = SMALL.moves.index((0, 0))
    steps = [
        _step([(10, 10)], [hit], [(11, 10)], False),  # hit, in reach
        _step([(10, 10)], [miss], [(11, 10)], False),  # miss, in reach
        _step([(10, 10)], [move], [(11, 10)], True),  # in reach, no attack; episode ends
    ]
    batch = torch.stack(steps, dim=1)  # [1, 3]
    (rec,) = tracker.update(batch)
    assert rec["length"] == 3
    assert (rec["red/attacks"], rec["red/attack_hits"], rec["red/reach_steps"]) == (2, 1, 3)
    assert rec["red/attack_accuracy"] == 0.5 and rec["red/reach_use"] == pytest.approx(1 / 3)
    assert not any(k.startswith("blue/attack") or k.startswith("blue/reach") for k in rec)
    # the counters restart with the next episode
    (rec,) = tracker.update(torch.stack([_step([(10, 10)], [move], [(14, 10)], True)], 1))
    assert rec["red/attacks"] == 0 and "red/attack_accuracy" not in rec
    assert "red/reach_use" not in rec
    post = _postfix(rec | {"red/reward": 0, "red/kills": 0, "red/survivors": 1}, ("red",), {})
    assert post["acc"] == "-"
    rec["red/attack_accuracy"] = 0.57
    assert _postfix(rec, ("red",), {})["acc"] == "57%"


def test_attack_value_gap_reads_hits_misses_and_moves() -> None:
    spec = AttackSpec.from_table("red", SMALL, "blue", 1)
    hit = _attack(SMALL, (1, 0))
    # agent 0: enemy east (one covered attack); agent 1: no enemy near (left out)
    td = _td("red", "blue", [(10, 10), (3, 20)], [0, 0], [(11, 10)])
    q = torch.zeros(1, 2, SMALL.n_actions)
    q[0, :, : SMALL.attack_base] = 1.0  # moves
    q[0, :, SMALL.attack_base :] = -1.0  # attacks that miss
    q[0, :, hit] = 5.0
    td.set(("red", "action_value"), q)
    gap = attack_value_gap(td, spec)
    assert gap["reach_steps"] == 1 and gap["hit"] == 5.0
    assert gap["miss"] == -1.0 and gap["move"] == 1.0 and gap["argmax_hits"] == 1.0
    q[0, 0, 0] = 9.0  # a move is now the largest
    assert attack_value_gap(td, spec)["argmax_hits"] == 0.0
    td.set(("red", "logits"), torch.zeros(1, 2, SMALL.n_actions))
    assert attack_value_gap(td, spec, ("red", "logits"))["hit"] == 0.0
    far = _td("red", "blue", [(3, 20)], [0], [(11, 10)])
    far.set(("red", "action_value"), torch.zeros(1, 1, SMALL.n_actions))
    assert attack_value_gap(far, spec) == {}
