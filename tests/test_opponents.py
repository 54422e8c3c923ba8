"""Action tables against a live MAgent2 GridWorld, and the fixed opponents."""

from __future__ import annotations

from collections.abc import Iterator

import magent2
import numpy as np
import pytest
import torch
from tensordict import TensorDict

from gamfq_trl.evaluation.actions import (
    ActionTable,
    action_table,
    attack_offsets,
    move_offsets,
)
from gamfq_trl.evaluation.opponents import (
    ChaserPolicy,
    RandomPolicy,
    ScriptedPolicy,
    make_opponent,
)
from gamfq_trl.evaluation.stats import battle_winner

gw = magent2.gridworld

try:
    from gamfq_trl.envs import make_env
except ImportError as exc:  # the env is written in parallel
    make_env = None
    _ENV_ERROR = f"gamfq_trl.envs.make_env is not importable: {exc}"
else:
    _ENV_ERROR = ""
needs_env = pytest.mark.skipif(make_env is None, reason=_ENV_ERROR)


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    """Tiny tensors: one thread is faster and immune to a busy machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


# ----------------------------------------------------------------------------- GridWorld

ROLES = {  # role: (width, speed, attack radius)
    "small": (1, 2.0, 1.5),
    "predator": (2, 2.0, 2.0),
    "prey": (1, 2.5, 0.0),
}


def _world(width: int, speed: float, attack: float, map_size: int = 20) -> gw.GridWorld:
    """One acting group plus a static 1x1 target group; hitting a target pays +1."""
    cfg = gw.Config()
    cfg.set({"map_width": map_size, "map_height": map_size})
    cfg.set({"minimap_mode": False, "embedding_size": 10})
    actor = cfg.register_agent_type(
        "actor",
        {
            "width": width,
            "length": width,
            "hp": 10,
            "speed": speed,
            "view_range": gw.CircleRange(6),
            "attack_range": gw.CircleRange(attack),
            "damage": 2,
        },
    )
    target = cfg.register_agent_type(
        "target",
        {"width": 1, "length": 1, "hp": 10, "speed": 0, "view_range": gw.CircleRange(1)},
    )
    ga, gt = cfg.add_group(actor), cfg.add_group(target)
    a, t = gw.AgentSymbol(ga, index="any"), gw.AgentSymbol(gt, index="any")
    cfg.add_reward_rule(gw.Event(a, "attack", t), receiver=a, value=1.0)
    return gw.GridWorld(cfg, map_size=map_size)


@pytest.mark.parametrize("role", list(ROLES))
def test_move_offsets_match_gridworld(role: str) -> None:
    width, speed, attack = ROLES[role]
    env = _world(width, speed, attack)
    actor = env.get_handles()[0]
    table = action_table(role)
    assert env.get_action_space(actor)[0] == table.n_actions == 21
    assert table.moves == move_offsets(speed)
    for act, (dx, dy) in enumerate(table.moves):
        env.reset()
        env.add_agents(actor, method="custom", pos=[[10, 10, 0]])
        env.set_action(actor, np.array([act], dtype=np.int32))
        env.step()
        assert tuple(env.get_pos(actor)[0]) == (10 + dx, 10 + dy), f"action {act}"
    assert table.moves[table.stay] == (0, 0)


@pytest.mark.parametrize("role", ["small", "predator"])
def test_attack_offsets_match_gridworld(role: str) -> None:
    width, speed, attack = ROLES[role]
    env = _world(width, speed, attack)
    actor, target = env.get_handles()
    table = action_table(role)
    assert table.attacks == attack_offsets(attack, width)
    assert len(table.attacks) == 8 and table.attack_base == 13
    for k, (dx, dy) in enumerate(table.attacks):
        hits = []
        for act in range(table.attack_base, table.n_actions):
            env.reset()
            env.add_agents(actor, method="custom", pos=[[10, 10, 0]])
            env.add_agents(target, method="custom", pos=[[10 + dx, 10 + dy, 0]])
            assert env.get_num(target) == 1
            env.set_action(actor, np.array([act], dtype=np.int32))
            env.set_action(target, np.array([0], dtype=np.int32))
            env.step()
            if env.get_reward(actor)[0] > 0.5:
                hits.append(act)
        assert hits == [table.attack_base + k], f"target at {(dx, dy)}"


@pytest.mark.parametrize(("width", "radius"), [(1, 2.0), (2, 1.5), (2, 2.5), (1, 1.0)])
def test_attack_count_matches_engine(width: int, radius: float) -> None:
    env = _world(width, 2.0, radius)
    actor = env.get_handles()[0]
    base, view2attack = env.get_view2attack(actor)
    n = len(attack_offsets(radius, width))
    assert base == 13
    assert int((view2attack >= 0).sum()) == n
    assert env.get_action_space(actor)[0] == 13 + n


# ----------------------------------------------------------------------------- policies


def _td(groups: dict[str, list[tuple[int, int]]], batch: bool = True) -> TensorDict:
    """A tensordict with (g, position/mask); (-1, -1) marks a dead agent."""
    data = {}
    for g, cells in groups.items():
        pos = torch.tensor(cells, dtype=torch.int64).reshape(-1, 2)
        data[(g, "position")] = pos[None] if batch else pos
        data[(g, "mask")] = (pos >= 0).all(-1)[None] if batch else (pos >= 0).all(-1)
    return TensorDict(data, batch_size=[1] if batch else [])


def _act(policy: ScriptedPolicy, td: TensorDict) -> list[int]:
    return policy(td)[policy.group, "action"].reshape(-1).tolist()


def test_scripted_battle_attacks_adjacent_enemy() -> None:
    table = action_table("small")
    policy = ScriptedPolicy("battle", "red", unstick=False)
    for k, (dx, dy) in enumerate(table.attacks):
        td = _td({"red": [(10, 10)], "blue": [(10 + dx, 10 + dy), (3, 3)]})
        assert _act(policy, td) == [table.attack_base + k]


def test_scripted_battle_moves_towards_nearest_and_stays_when_idle() -> None:
    table = action_table("small")
    policy = ScriptedPolicy("battle", "blue", unstick=False)
    td = _td({"blue": [(5, 5), (-1, -1)], "red": [(12, 5), (20, 20)]})
    a = _act(policy, td)
    assert table.moves[a[0]] == (2, 0)  # straight at the nearest enemy
    assert a[1] == table.stay  # dead
    td = _td({"blue": [(5, 5)], "red": [(-1, -1)]})
    assert _act(policy, td) == [table.stay]  # no living enemy
    td = _td({"blue": [(1, 1)], "red": [(1, 1 + 5)]})
    assert table.moves[_act(policy, td)[0]] == (0, 2)
    td = _td({"blue": [(5, 5)], "red": [(6, 7)]})  # one step from attack range
    dx, dy = table.moves[_act(policy, td)[0]]
    assert max(abs(6 - 5 - dx), abs(7 - 5 - dy)) == 1  # ends adjacent, not on the enemy


def test_scripted_unstick_attacks_obstacle_or_dodges_teammate() -> None:
    table = action_table("small")
    policy = ScriptedPolicy("battle", "red")
    td = _td({"red": [(5, 5)], "blue": [(15, 5)]})
    first = _act(policy, td)[0]
    assert table.moves[first] == (2, 0)
    # still in place after a move: attack towards the target (an obstacle is there)
    assert _act(policy, td) == [table.attack_base + table.attacks.index((1, 0))]
    # with a teammate in the way it takes some move instead of hitting the teammate
    policy.reset_state()
    td = _td({"red": [(5, 5), (6, 5)], "blue": [(15, 5)]})
    _act(policy, td)
    assert _act(policy, td)[0] < table.attack_base


def test_scripted_predator_and_prey() -> None:
    pred = action_table("predator")
    policy = ScriptedPolicy("predator_prey", "predator", unstick=False)
    for k, (dx, dy) in enumerate(pred.attacks):
        td = _td({"predator": [(10, 10)], "prey": [(10 + dx, 10 + dy)]})
        assert _act(policy, td) == [pred.attack_base + k]
    td = _td({"predator": [(10, 10)], "prey": [(9, 9)]})  # diagonal corner: out of reach
    assert _act(policy, td)[0] < pred.attack_base
    prey = action_table("prey")
    flee = ScriptedPolicy("predator_prey", "prey")
    td = _td({"prey": [(10, 10)], "predator": [(12, 10), (-1, -1)]})
    dx, dy = prey.moves[_act(flee, td)[0]]
    assert dx < 0  # away from the predator block at x = 12..13
    td = _td({"prey": [(1, 1)], "predator": [(3, 3)]})  # cornered: stays inside the map
    dx, dy = prey.moves[_act(flee, td)[0]]
    assert 1 + dx >= 1 and 1 + dy >= 1


def _gap(a: tuple[int, int], wa: int, b: tuple[int, int], wb: int) -> float:
    """Euclidean gap between two blocks, written out per axis (the test's own geometry)."""
    d = [max(b[i] - (a[i] + wa - 1), a[i] - (b[i] + wb - 1), 0) for i in (0, 1)]
    return (d[0] ** 2 + d[1] ** 2) ** 0.5


def _best_moves(
    table: ActionTable, pos, target, wt: int, map_size: int = 28, flee=False, step=False
):
    """Indices of the in-bounds moves that minimise (maximise when ``flee``) the body gap to
    ``target``, never onto it; with ``step`` only the single-cell steps and stay."""
    w, scores = table.width, {}
    for i, (dx, dy) in enumerate(table.moves):
        new = (pos[0] + dx, pos[1] + dy)
        if not all(1 <= c <= map_size - 1 - w for c in new):
            continue
        if step and max(abs(dx), abs(dy)) > 1:
            continue
        g = _gap(new, w, target, wt)
        if g > 0 or flee:
            scores[i] = -g if flee else g
    best = min(scores.values())
    return {i for i, v in scores.items() if abs(v - best) < 1e-9}


def test_chaser_attacks_edge_adjacent_enemy_only() -> None:
    small = action_table("small")
    policy = ChaserPolicy("battle", "red")
    for k, (dx, dy) in enumerate(small.attacks):
        td = _td({"red": [(10, 10)], "blue": [(10 + dx, 10 + dy), (3, 3)]})
        a = _act(policy, td)[0]
        if abs(dx) + abs(dy) == 1:  # shares an edge: attack it
            assert a == small.attack_base + k, (dx, dy)
        else:  # diagonal: step beside it, the first such step in action order
            assert a == min(_best_moves(small, (10, 10), (10 + dx, 10 + dy), 1, step=True))
            assert small.moves[a] in [(dx, 0), (0, dy)]
            assert small.moves[a] == ((0, dy) if dy < 0 else (dx, 0)), (dx, dy)
    # two adjacent enemies: the first attack cell in action order
    td = _td({"red": [(10, 10)], "blue": [(11, 10), (10, 9)]})
    assert _act(policy, td) == [small.attack_base + small.attacks.index((0, -1))]
    # a 2x2 predator's 8 attack cells all share an edge with its body
    pred = action_table("predator")
    policy = ChaserPolicy("predator_prey", "predator")
    for k, (dx, dy) in enumerate(pred.attacks):
        td = _td({"predator": [(10, 10)], "prey": [(10 + dx, 10 + dy), (3, 3)]})
        assert _act(policy, td) == [pred.attack_base + k]


def test_chaser_single_steps_towards_nearest() -> None:
    small = action_table("small")
    policy = ChaserPolicy("battle", "blue")
    td = _td({"blue": [(5, 5), (-1, -1)], "red": [(12, 5), (20, 20)]})
    a = _act(policy, td)
    assert small.moves[a[0]] == (1, 0) and a[1] == small.stay  # one cell, not two; dead
    cases = [((5, 5), (6, 7)), ((5, 5), (9, 8)), ((1, 1), (1, 6)), ((20, 3), (14, 9))]
    for pos, target in cases:
        td = _td({"blue": [pos], "red": [target, (26, 26)]})
        a = _act(policy, td)[0]
        assert a == min(_best_moves(small, pos, target, 1, step=True)), (pos, target)
        assert max(map(abs, small.moves[a])) == 1
    assert [small.moves[_act(policy, _td({"blue": [p], "red": [t]}))[0]] for p, t in cases] == [
        (1, 1),
        (1, 1),
        (0, 1),
        (-1, 1),
    ]
    # equally near enemies: the first one in slot order
    td = _td({"blue": [(10, 10)], "red": [(10, 14), (14, 10)]})
    assert small.moves[_act(policy, td)[0]] == (0, 1)
    td = _td({"blue": [(5, 5)], "red": [(-1, -1)]})
    assert _act(policy, td) == [small.stay]  # no living enemy
    # a 2x2 predator steps one cell towards the prey (a diagonal corner is out of reach)
    pred = action_table("predator")
    policy = ChaserPolicy("predator_prey", "predator")
    for prey in [(13, 13), (14, 12), (10, 15), (5, 6), (9, 9)]:
        td = _td({"predator": [(10, 10)], "prey": [prey]})
        a = _act(policy, td)[0]
        assert a == min(_best_moves(pred, (10, 10), prey, 1, step=True)), prey
    td = _td({"predator": [(10, 10)], "prey": [(13, 13)]})
    assert pred.moves[_act(policy, td)[0]] == (1, 1)


def test_chaser_is_deterministic_without_unstick_memory() -> None:
    table = action_table("small")
    policy = ChaserPolicy("battle", "red", generator=torch.Generator().manual_seed(0))
    assert policy.tie_noise == 0 and not policy.unstick
    td = _td({"red": [(5, 5), (5, 7)], "blue": [(15, 5), (15, 9)]})
    runs = [_act(policy, td) for _ in range(3)]  # same positions: same actions, no memory
    assert runs == [runs[0]] * 3 and table.moves[runs[0][0]] == (1, 0)


def test_chaser_prey_single_step_flee() -> None:
    prey = action_table("prey")
    flee = ChaserPolicy("predator_prey", "prey")
    for pos, pred in [
        ((10, 10), (12, 10)),
        ((1, 1), (3, 3)),
        ((2, 12), (4, 11)),
        ((5, 20), (3, 24)),
    ]:
        td = _td({"prey": [pos], "predator": [pred, (-1, -1)]})
        a = _act(flee, td)[0]
        assert a == min(_best_moves(prey, pos, pred, 2, flee=True, step=True)), (pos, pred)
        assert max(map(abs, prey.moves[a])) <= 1
    td = _td({"prey": [(10, 10)], "predator": [(12, 10)]})
    assert prey.moves[_act(flee, td)[0]] == (-1, -1)
    # the scripted prey runs at full speed and keeps off the walls on ties; the chaser not
    scripted = ScriptedPolicy("predator_prey", "prey", tie_noise=0.0)
    assert max(map(abs, prey.moves[_act(scripted, td)[0]])) == 2
    assert scripted.wall_weight > 0 == flee.wall_weight


def test_step_and_attack_cell_options() -> None:
    small = action_table("small")
    rook = ScriptedPolicy("battle", "red", step="rook", tie_noise=0.0, unstick=False)
    td = _td({"red": [(5, 5)], "blue": [(9, 9)]})
    assert small.moves[_act(rook, td)[0]] == (1, 0)  # diagonal steps barred; first of a tie
    edge = ScriptedPolicy("battle", "red", attack_cells="edge", unstick=False)
    td = _td({"red": [(10, 10)], "blue": [(11, 11)]})
    assert _act(edge, td)[0] < small.attack_base  # a diagonal enemy is not attacked
    assert _act(ScriptedPolicy("battle", "red"), td) == [small.attack_base + 7]
    with pytest.raises(ValueError, match="step"):
        ScriptedPolicy("battle", "red", step="queen")
    with pytest.raises(ValueError, match="attack_cells"):
        ChaserPolicy("battle", "red", attack_cells="corners")


def test_policies_unbatched_and_batched_shapes() -> None:
    td = _td({"red": [(5, 5), (6, 6)], "blue": [(9, 9)]}, batch=False)
    out = ScriptedPolicy("battle", "red")(td)
    assert out["red", "action"].shape == (2,) and out["red", "action"].dtype == torch.int64
    g = torch.Generator().manual_seed(0)
    td = TensorDict({("blue", "mask"): torch.ones(3, 25, dtype=torch.bool)}, [3])
    a = RandomPolicy("blue", 21, g)(td)["blue", "action"]
    assert a.shape == (3, 25) and a.dtype == torch.int64
    assert int(a.min()) >= 0 and int(a.max()) < 21
    b = RandomPolicy("blue", 21, torch.Generator().manual_seed(0))(td.clone())["blue", "action"]
    assert torch.equal(a, b)
    assert isinstance(make_opponent("scripted", "battle", "blue"), ScriptedPolicy)
    assert isinstance(make_opponent("random", "battle", "blue"), RandomPolicy)
    assert isinstance(make_opponent("chaser", "battle", "blue"), ChaserPolicy)
    with pytest.raises(ValueError, match="chaser"):
        make_opponent("nope", "battle", "blue")
    with pytest.raises(ValueError, match="approach"):
        ScriptedPolicy("battle", "red", approach="nope")
    with pytest.raises(ValueError):
        ScriptedPolicy("battle", "prey")
    assert isinstance(action_table("small"), ActionTable)


# ----------------------------------------------------------------------------- make_env


def _rounds(task: str, pol_a: str, pol_b: str, n: int, max_steps: int, seed: int = 0) -> list:
    """Play ``n`` rounds (one per world) and return (outcome, survivors, rewards) per world."""
    from tensordict.nn import TensorDictSequential

    env = make_env(task, num_envs=n, seed=seed, max_steps=max_steps)
    ga, gb = env.group_names
    g = torch.Generator().manual_seed(seed)

    def build(kind: str, group: str):
        if kind == "scripted":
            return ScriptedPolicy.from_env(env, group, g)
        if kind == "chaser":
            return ChaserPolicy.from_env(env, group, g)
        return RandomPolicy(group, env.n_actions[group], g)

    policy = TensorDictSequential(build(pol_a, ga), build(pol_b, gb))
    ro = env.rollout(max_steps, policy=policy, break_when_any_done=False)
    for grp in (ga, gb):  # every action is inside the env's action spec
        assert env.full_action_spec[grp, "action"].is_in(ro[grp, "action"][:, 0])
        assert ro[grp, "action"].dtype == torch.int64
    first_done = ro["next", "done"][..., 0].float().argmax(1)
    out = []
    for b in range(n):
        t = int(first_done[b])
        sa = int(ro["next", ga, "mask"][b, t].sum())
        sb = int(ro["next", gb, "mask"][b, t].sum())
        ra = float(ro["next", ga, "reward"][b, : t + 1].sum())
        rb = float(ro["next", gb, "reward"][b, : t + 1].sum())
        out.append((battle_winner(sa, sb, ra, rb), (sa, sb), (ra, rb)))
    return out


@needs_env
@pytest.mark.parametrize("task", ["battle", "battle_gathering"])
def test_scripted_beats_random(task: str) -> None:
    res = _rounds(task, "scripted", "random", n=10, max_steps=60)
    assert sum(o == "a" for o, _, _ in res) >= 9, res
    res = _rounds(task, "random", "scripted", n=4, max_steps=60, seed=1)  # other side
    assert sum(o == "b" for o, _, _ in res) >= 4, res


@needs_env
def test_predator_prey_opponents_run() -> None:
    scripted = _rounds("predator_prey", "scripted", "random", n=3, max_steps=40)
    random = _rounds("predator_prey", "random", "random", n=3, max_steps=40)
    prey_left = [sum(s[1] for _, s, _ in r) for r in (scripted, random)]
    assert prey_left[0] < prey_left[1], prey_left  # scripted predators catch more prey


@needs_env
@pytest.mark.parametrize("task", ["battle", "battle_gathering"])
def test_chaser_beats_random(task: str) -> None:
    res = _rounds(task, "chaser", "random", n=10, max_steps=60)
    assert sum(o == "a" for o, _, _ in res) >= 9, res
    res = _rounds(task, "random", "chaser", n=4, max_steps=60, seed=1)  # other side
    assert sum(o == "b" for o, _, _ in res) >= 4, res


@needs_env
def test_chaser_predators_catch_more_than_random() -> None:
    chaser = _rounds("predator_prey", "chaser", "random", n=3, max_steps=40)
    random = _rounds("predator_prey", "random", "random", n=3, max_steps=40)
    prey_left = [sum(s[1] for _, s, _ in r) for r in (chaser, random)]
    assert prey_left[0] < prey_left[1], prey_left
