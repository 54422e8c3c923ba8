"""Tests of gamfq_trl.envs (batched TorchRL env, PettingZoo env, task configs)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs, step_mdp

from gamfq_trl.envs import (
    TASKS,
    BattleConfig,
    BattleGatheringConfig,
    group_names,
    make_env,
    make_pettingzoo_env,
)

EXPECTED = {
    "battle": {"red": 25, "blue": 25},
    "battle_gathering": {"red": 25, "blue": 25},
    "predator_prey": {"predator": 40, "prey": 20},
}
ATTACK_EAST, STAY = 17, 6  # battle 'small' agents: base 13 + view2attack[c, c+1]; centre move


def _mdp(env, td):
    return step_mdp(
        td, reward_keys=env.reward_keys, action_keys=env.action_keys, done_keys=env.done_keys
    )


def _random_actions(env, steps: int, seed: int = 0) -> list[dict[str, torch.Tensor]]:
    gen = torch.Generator().manual_seed(seed)
    return [
        {
            g: torch.randint(env.n_actions[g], (env.num_envs, env.n_agents[g]), generator=gen)
            for g in env.group_names
        }
        for _ in range(steps)
    ]


def _run(env, actions):
    td = env.reset()
    out = []
    for a in actions:
        for g, v in a.items():
            td[g, "action"] = v
        td = env.step(td)
        out.append(td.clone())
        td = _mdp(env, td)
    return torch.stack(out)


@pytest.mark.parametrize("task", list(TASKS))
def test_agent_counts(task):
    env = make_env(task, seed=0)
    td = env.reset()
    assert env.group_names == group_names(task) == tuple(EXPECTED[task])
    for g, n in EXPECTED[task].items():
        assert env.n_agents[g] == n and env.n_actions[g] == 21
        assert td[g, "observation"].shape == (1, n, env.obs_dim[g])
        assert td[g, "mask"].all()
    pz = make_pettingzoo_env(task, seed=0)
    pz.reset(seed=0)
    assert len(pz.agents) == sum(EXPECTED[task].values())


def test_food_count():
    env = make_env("battle_gathering", seed=0)
    env.reset()
    st = env.state_arrays()
    assert st["alive"][0, env._N :].sum() == 223


@pytest.mark.parametrize("task", list(TASKS))
def test_check_env_specs(task):
    check_env_specs(make_env(task, num_envs=2, seed=1, max_steps=20))


def test_check_env_specs_view_grid_and_all():
    env = make_env("battle", num_envs=2, seed=1, view_grid=True, neighborhood="all")
    check_env_specs(env)
    td = env.reset()
    assert td["red", "view"].shape == (2, 25, 5, 13, 13)
    assert td["red", "neighbor_index"].max() < 50


def test_determinism():
    env_a = make_env("battle", num_envs=2, seed=3)
    env_b = make_env("battle", num_envs=2, seed=3)
    acts = _random_actions(env_a, 40)
    ra, rb = _run(env_a, acts), _run(env_b, acts)
    assert (ra == rb).all()
    env_b.set_seed(3)
    assert (_run(env_b, acts) == ra).all()
    env_c = make_env("battle", num_envs=2, seed=4)
    assert not (_run(env_c, acts) == ra).all()


def _neighbor_sets(td, g, n):
    idx, mask = td[g, "neighbor_index"][0], td[g, "neighbor_mask"][0]
    return [set(idx[i][mask[i]].tolist()) for i in range(n)]


def test_radius_superset():
    kw = dict(seed=5, max_neighbors=50)
    small, big = make_env("battle", radius=3, **kw), make_env("battle", radius=8, **kw)
    acts = _random_actions(small, 15)
    rs, rb = _run(small, acts), _run(big, acts)
    grew = False
    for t in (0, 7, 14):
        for g in small.group_names:
            s_sets = _neighbor_sets(rs[t]["next"], g, 25)
            b_sets = _neighbor_sets(rb[t]["next"], g, 25)
            assert all(s <= b for s, b in zip(s_sets, b_sets))
            grew |= any(s < b for s, b in zip(s_sets, b_sets))
    assert grew


@pytest.mark.parametrize("task", ["battle", "predator_prey"])
def test_neighbors_are_alive_teammates_within_radius(task):
    env = make_env(task, seed=2, max_neighbors=60)
    acts = _random_actions(env, 30)
    roll = _run(env, acts)
    for t in (0, 29):
        nxt = roll[t]["next"]
        for g in env.group_names:
            R = env.radius[g]
            pos = nxt[g, "position"][0]
            alive = nxt[g, "mask"][0]
            idx, mask = nxt[g, "neighbor_index"][0], nxt[g, "neighbor_mask"][0]
            dist = (pos[:, None] - pos[None]).abs().sum(-1)
            for i in range(env.n_agents[g]):
                got = set(idx[i][mask[i]].tolist())
                want = set()
                if alive[i]:
                    want = {j for j in range(len(pos)) if j != i and alive[j] and dist[i, j] < R}
                assert got == want
                assert (idx[i][~mask[i]] == i).all()


@dataclass
class _Fight(BattleConfig):
    """Red line at x=5 facing blue line at x=6; optionally one blue far away."""

    straggler: bool = True

    def placement(self, rng):
        blue = [[6, y, 0] for y in range(3, 7)]
        if self.straggler:
            blue.append([10, 10, 0])
        return [[[5, y, 0] for y in range(3, 7)], blue]


def _fight(cfg, steps):
    env = make_env(cfg)
    td = env.reset()
    out = []
    for _ in range(steps):
        td["red", "action"] = torch.full((1, cfg.n_red), ATTACK_EAST)
        td["blue", "action"] = torch.full((1, cfg.n_blue), STAY)
        td = env.step(td)
        out.append(td.clone())
        if td["next", "done"].all():
            break
        td = _mdp(env, td)
    return torch.stack(out)


def test_dead_agents_masked():
    cfg = _Fight(map_size=12, n_red=4, n_blue=5, seed=0)
    roll = _fight(cfg, 12)
    mask_next = roll["next", "blue", "mask"][:, 0]  # [T, 5]
    died = roll["blue", "mask"][:, 0] & ~mask_next
    assert died.any(), "the scripted fight must kill someone"
    t_death = int(died.any(1).nonzero()[0])
    assert died[t_death, :4].all() and not died[:, 4].any()
    step = roll[t_death]["next"]
    assert step["blue", "terminated"][0, :4].all() and not step["blue", "terminated"][0, 4]
    assert (step["blue", "reward"][0, :4, 0] < -0.09).all()  # death penalty
    assert (step["red", "reward"][0, :, 0] > 100).all()  # kill reward 200
    assert not step["done"].any()
    for t in range(t_death + 1, len(roll)):
        nxt = roll[t]["next"]
        assert not roll[t]["blue", "mask"][0, :4].any()
        assert (nxt["blue", "observation"][0, :4] == 0).all()
        assert (nxt["blue", "reward"][0, :4] == 0).all()
        assert nxt["blue", "done"][0, :4].all() and not nxt["blue", "terminated"][0, :4].any()
        assert (nxt["blue", "position"][0, :4] == -1).all()
        assert (nxt["blue", "prev_action"][0, :4] == 0).all()
    assert len(roll) > t_death + 2


def test_wipe_out_terminates():
    cfg = _Fight(map_size=12, n_red=4, n_blue=4, seed=0, straggler=False)
    roll = _fight(cfg, 20)
    last = roll[-1]["next"]
    assert last["terminated"].all() and last["done"].all() and not last["truncated"].any()
    assert last["red", "terminated"].all() and last["blue", "terminated"].all()
    assert not roll[:-1]["next", "done"].any()


def test_truncation_and_partial_reset():
    env = make_env("battle", num_envs=2, seed=0, max_steps=4)
    roll = _run(env, _random_actions(env, 4))
    last = roll[-1]["next"]
    assert last["truncated"].all() and not last["terminated"].any()
    assert (last["red", "truncated"] == last["red", "mask"].unsqueeze(-1)).all()
    before = env.state_arrays()
    td = _mdp(env, roll[-1])
    td["_reset"] = torch.tensor([[True], [False]])
    td = env.reset(td)
    after = env.state_arrays()
    assert after["t"].tolist() == [0, 4]
    assert (after["position"][1] == before["position"][1]).all()
    assert td["done"][:, 0].tolist() == [False, True]  # world 1 was not reset


def test_collector_auto_reset():
    from torchrl.collectors import Collector

    env = make_env("battle", num_envs=2, seed=0, max_steps=5)
    coll = Collector(
        env, None, frames_per_batch=24, total_frames=24, auto_register_policy_transforms=False
    )
    batch = next(iter(coll))
    coll.shutdown()
    assert batch["next", "truncated"].sum() >= 4  # both worlds truncated at least twice
    assert batch["red", "mask"].all()


def test_pettingzoo_wrapper():
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    env = PettingZooWrapper(make_pettingzoo_env("battle", seed=0), use_mask=True, done_on_any=False)
    roll = env.rollout(3)
    assert roll["next", "red", "reward"].shape == (3, 25, 1)


@pytest.mark.parametrize("task", list(TASKS))
def test_render(task):
    pz = make_pettingzoo_env(task, seed=0, render_mode="rgb_array")
    pz.reset(seed=0)
    frame = pz.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    env = make_env(task, seed=0)
    env.reset()
    assert env.render_frame().shape == frame.shape


@pytest.mark.parametrize("value", [-1, 21, 99])
def test_out_of_range_action_raises_before_stepping(value):
    env = make_env("battle", seed=0)
    td = env.reset()
    before = env.state_arrays()
    td["red", "action"] = torch.zeros(1, 25, dtype=torch.int64)
    td["blue", "action"] = torch.zeros(1, 25, dtype=torch.int64)
    td["blue", "action"][0, 3] = value
    with pytest.raises(ValueError, match=rf"action={value} of group 'blue'.*\[0, 21\)") as exc:
        env.step(td)
    assert "\n" not in str(exc.value)
    assert all(np.array_equal(before[k], v) for k, v in env.state_arrays().items())


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        (dict(task="nope"), r"task='nope'.*battle, battle_gathering, predator_prey"),
        (dict(task="battle", radius=0), r"radius=0"),
        (dict(task="battle", map_size=10), r"map_size=10.*>= 12"),
        (dict(task="battle", n_red=400), r"n_red=400"),
        (dict(task="predator_prey", n_predator=500), r"n_predator=500"),
        (dict(task="battle", max_neighbors=0), r"max_neighbors=0"),
        (dict(task="battle", max_steps=-1), r"max_steps=-1"),
        (dict(task="battle", neighborhood="x"), r"neighborhood='x'"),
        (dict(task="battle", bogus=1), r"bogus"),
        (dict(task="battle_gathering", n_food=0), r"n_food=0.*>= 1.*task=battle"),
        (dict(task="battle_gathering", food_kill_reward="80x"), r"food_kill_reward='80x'.*number"),
    ],
)
def test_bad_inputs(kwargs, pattern, monkeypatch):
    import magent2

    def no_world(*a, **k):
        raise AssertionError("a world was built before validation")

    monkeypatch.setattr(magent2, "GridWorld", no_world)
    for factory in (make_env, make_pettingzoo_env):
        with pytest.raises(ValueError, match=pattern) as exc:
            factory(**kwargs)
        assert "\n" not in str(exc.value)


@pytest.mark.parametrize("task", list(TASKS))
def test_hydra_env_configs(task):
    from conftest import compose_config
    from omegaconf import OmegaConf

    cfg = OmegaConf.to_container(compose_config([f"env={task}"]).env, resolve=True)
    assert cfg["view_grid"] is True  # the training default follows algo.view_grid
    env = make_env(**cfg)
    assert env.task.name == task and env.n_agents == EXPECTED[task]


# ---------------------------------------------------------------- food layout


def _reachable(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """4-connected BFS over ``free`` cells from ``start``."""
    from collections import deque

    seen = np.zeros_like(free)
    seen[start] = True
    todo = deque([start])
    while todo:
        x, y = todo.popleft()
        for nx, ny in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if free[nx, ny] and not seen[nx, ny]:
                seen[nx, ny] = True
                todo.append((nx, ny))
    return seen


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_food_leaves_teams_connected(seed):
    """Every red agent can walk to every blue agent at reset without eating food."""
    env = make_env("battle_gathering", seed=seed)
    env.reset()
    st = env.state_arrays()
    m, N = env.task.map_size, env._N
    pos, alive = st["position"][0], st["alive"][0]
    assert alive.all() and alive[N:].sum() == 223
    free = np.zeros((m, m), dtype=bool)
    free[1:-1, 1:-1] = True  # the engine's wall border
    fx, fy = pos[N:].T
    free[fx, fy] = False
    red, blue = pos[: env.n_agents["red"]], pos[env.n_agents["red"] : N]
    seen = _reachable(free, tuple(red[0]))
    assert seen[red[:, 0], red[:, 1]].all() and seen[blue[:, 0], blue[:, 1]].all()
    # food keeps off the team blocks: no food within one cell (8-neighbourhood) of an agent
    cheb = np.abs(pos[N:, None] - pos[None, :N]).max(-1)
    assert cheb.min() >= 2


def test_food_layout_is_fixed():
    """The layout does not depend on the seed or on which side red starts."""
    cells = set()
    for seed in range(4):
        env = make_env("battle_gathering", seed=seed)
        env.reset()
        cells.add(tuple(map(tuple, env.state_arrays()["position"][0, env._N :].tolist())))
    assert len(cells) == 1


@dataclass
class _Feast(BattleGatheringConfig):
    """One red agent with a food cell east of it; blue far away."""

    def placement(self, rng):
        return [[[5, 5, 0]], [[12, 12, 0]], [[6, 5, 0]]]


def _feast_reward(**food) -> tuple[float, int]:
    """Red's total reward for chewing through its food cell, and the attacks it took."""
    env = make_env(_Feast(map_size=16, n_red=1, n_blue=1, n_food=1, seed=0, **food))
    td = env.reset()
    total = 0.0
    for attacks in range(1, 40):
        td["red", "action"] = torch.full((1, 1), ATTACK_EAST)
        td["blue", "action"] = torch.full((1, 1), STAY)
        td = env.step(td)
        total += float(td["next", "red", "reward"].sum())
        if not env.state_arrays()["alive"][0, env._N :].any():
            return total, attacks
        td = _mdp(env, td)
    raise AssertionError("the food cell never died")


def test_battle_gathering_training_default_pays_a_food_cell_like_a_kill():
    """The Hydra default (food kill 5 = kill reward, no per-attack food reward) reaches the
    engine; the paper's values (80, +0.5 per attack) stay an override away."""
    from conftest import compose_config

    env_cfg = compose_config(["env=battle_gathering"]).env
    default = {k: env_cfg[k] for k in ("food_kill_reward", "attack_food_reward")}
    assert default == {"food_kill_reward": 5.0, "attack_food_reward": 0.0}
    assert env_cfg.kill_reward == default["food_kill_reward"]
    none, n = _feast_reward(food_kill_reward=0.0, attack_food_reward=0.0)
    assert n == 13  # 25 hp at 2 damage per hit
    got, _ = _feast_reward(**default)
    paper, _ = _feast_reward(food_kill_reward=80.0, attack_food_reward=0.5)
    assert got - none == pytest.approx(5.0, abs=1e-4)
    # MAgent2 pays the attack-food reward on every blow but the one that kills
    assert paper - none == pytest.approx(80.0 + 0.5 * (n - 1), abs=1e-4)


# ---------------------------------------------------------------- per-group radius


def test_set_group_radius():
    kw = dict(seed=5, max_neighbors=50)
    mixed, small, big = (make_env("battle", radius=r, **kw) for r in (3, 3, 8))
    mixed.set_group_radius("blue", 8)
    assert mixed.radius == {"red": 3, "blue": 8}
    acts = _random_actions(mixed, 6)
    rm, rs, rb = _run(mixed, acts), _run(small, acts), _run(big, acts)
    for key in ("observation", "neighbor_index", "neighbor_mask"):
        assert (rm["next", "red", key] == rs["next", "red", key]).all()
        assert (rm["next", "blue", key] == rb["next", "blue", key]).all()
    assert not (rs["next", "blue", "neighbor_mask"] == rb["next", "blue", "neighbor_mask"]).all()


@pytest.mark.parametrize(
    "group, radius, pattern",
    [("green", 3, r"group='green'.*red, blue"), ("red", 0, r"radius=0"), ("red", 2.5, r"2\.5")],
)
def test_set_group_radius_bad(group, radius, pattern):
    env = make_env("battle", seed=0)
    with pytest.raises(ValueError, match=pattern) as exc:
        env.set_group_radius(group, radius)
    assert "\n" not in str(exc.value) and env.radius == {"red": 6, "blue": 6}


# ---------------------------------------------------------------- regression pins
# Digests of seeded rollouts, recorded before the speed work on the batched env: any change
# of the outputs for a seed (values, dtypes, keys) changes them. Re-pin only on purpose.


def _digest(td) -> str:
    import hashlib

    h = hashlib.sha256()
    for key in sorted(td.keys(True, True), key=str):
        v = td.get(key)
        if v.is_floating_point():
            v = v + 0.0  # -0.0 -> 0.0: equal values, whatever the sign of a zero
        h.update(repr((key, v.dtype, tuple(v.shape))).encode())
        h.update(v.contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


PINNED = {
    "battle": "75cfd72542d4d8d7",
    "battle_gathering": "05610654d506aba3",
    "predator_prey": "8f03dff4b99d47e3",
    "battle_view_all": "8bd8f57c9121809c",  # re-pinned: reset views now filled
    "collector": "b0cabda4cc66a902",
}


def _pinned_rollout(name):
    opts = {"battle_view_all": dict(task="battle", view_grid=True, neighborhood="all", radius=4)}
    env = make_env(**opts.get(name, {"task": name}), num_envs=2, seed=11, max_steps=25)
    roll = _run(env, _random_actions(env, 30, seed=1))  # crosses a truncation (no reset)
    return roll


@pytest.mark.parametrize("name", ["battle", "battle_gathering", "predator_prey", "battle_view_all"])
def test_pinned_rollout(name):
    assert _digest(_pinned_rollout(name)) == PINNED[name]


def _collector_batch():
    """Collector with partial resets: 2 small predator-prey worlds whose prey die at
    different steps, random actions from torch's seeded global RNG."""
    from torchrl.collectors import Collector

    env = make_env(
        "predator_prey", num_envs=2, seed=3, max_steps=40, map_size=16, n_predator=12, n_prey=2
    )
    torch.manual_seed(0)
    coll = Collector(
        env, None, frames_per_batch=160, total_frames=160, auto_register_policy_transforms=False
    )
    batch = next(iter(coll))
    coll.shutdown()
    return batch


def test_pinned_collector_partial_resets():
    batch = _collector_batch()
    done = batch["next", "done"][..., 0]  # [2, T]
    assert done.any() and not (done[0] == done[1]).all()  # the worlds reset at different steps
    assert _digest(batch.exclude("collector")) == PINNED["collector"]


def test_step_and_maybe_reset_matches_envbase():
    """The env's step_and_maybe_reset equals torchrl's generic one, across partial resets."""
    from torchrl.envs import EnvBase

    kw = dict(num_envs=2, seed=3, max_steps=40, map_size=16, n_predator=12, n_prey=2)
    fast, slow = make_env("predator_prey", **kw), make_env("predator_prey", **kw)
    acts = _random_actions(fast, 90)
    ta, tb = fast.reset(), slow.reset()
    ta["extra", "x"] = tb["extra", "x"] = torch.zeros(2, 3)  # other root entries are kept
    resets = 0
    for a in acts:
        for g, v in a.items():
            ta[g, "action"], tb[g, "action"] = v, v.clone()
        sa, ta = fast.step_and_maybe_reset(ta)
        sb, tb = EnvBase._step_and_maybe_reset(slow, tb)
        resets += int(sa["next", "done"].sum())
        for x, y in ((sa, sb), (ta, tb)):
            assert set(x.keys(True, True)) == set(y.keys(True, True))
            assert all((x[k] == y[k]).all() for k in y.keys(True, True))
    assert resets >= 3


# ---------------------------------------------------------------- compiled features vs numpy spec
def _kernel_leaves(state, groups, radius, k, a_max, neighborhood, food_id, order="column"):
    """fill_group over each group of a synthetic state, concatenated along the agent dim."""
    from gamfq_trl.envs.features import fill_group, slot_ranks

    pos, alive, hp, prev, last_rew, team = state
    B, N = prev.shape
    rank, unrank = slot_ranks(list(groups), len(team) - N, order)
    out = {}
    lo = 0
    for gid, (n, R) in enumerate(zip(groups, radius)):
        hi = lo + n
        nb = (lo, hi) if neighborhood == "team" else (0, N)
        arrays = {
            "observation": np.empty((B, n, 4 + a_max + 7 * k), np.float32),
            "prev_action": np.empty((B, n, a_max), np.float32),
            "neighbor_index": np.empty((B, n, k), np.int64),
            "neighbor_mask": np.empty((B, n, k), bool),
            "mask": np.empty((B, n), bool),
            "position": np.empty((B, n, 2), np.int64),
        }
        rest = [np.empty((B, n, 1), np.float32)] + [np.empty((B, n, 1), bool) for _ in range(3)]
        r = np.float32(R)
        fill_group(
            pos, alive, hp, prev, last_rew, team, rank[gid], unrank[gid], lo, hi, gid, food_id,
            r, np.float32(1) / r,
            *nb, a_max, np.float32(1 / 9), np.float32(1 / 200), False,
            np.zeros((1, 1), np.float32), np.zeros((1, 1), bool), np.zeros(1, bool),
            np.zeros(1, bool), *arrays.values(), *rest,
        )  # fmt: skip
        assert not rest[1].any() and not rest[3].any()  # reset output: nothing done
        for key, v in arrays.items():
            out.setdefault(key, []).append(v)
        lo = hi
    return {key: np.concatenate(v, 1) for key, v in out.items()}


@pytest.mark.parametrize("order", ["column", "ego"])
@pytest.mark.parametrize("neighborhood", ["team", "all"])
@pytest.mark.parametrize("k", [3, 20])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fill_group_matches_numpy_reference(order, neighborhood, k, seed):
    """The compiled kernel equals the plain-numpy specification on random crowded states
    (dead agents and eaten food, distance ties, K below and above the number of entities)."""
    from gamfq_trl.envs.features import reference_features, slot_ranks

    rng = np.random.default_rng(seed)
    B, groups, n_food, a_max = 3, (5, 7), 4, 6
    N, M = sum(groups), sum(groups) + n_food
    radius = (4, 6)
    alive = rng.random((B, M)) < 0.75
    pos = np.where(alive[..., None], rng.integers(0, 10, (B, M, 2)), -1).astype(np.int64)
    hp = np.where(alive, rng.random((B, M)), 0.0).astype(np.float32)
    prev = np.where(alive[:, :N], rng.integers(0, a_max, (B, N)), -1).astype(np.int64)
    last_rew = rng.normal(size=(B, N)).astype(np.float32)
    team = np.repeat(np.arange(3), [*groups, n_food]).astype(np.int64)
    state = (pos, alive, hp, prev, last_rew, team)
    got = _kernel_leaves(state, groups, radius, k, a_max, neighborhood, food_id=2, order=order)
    row_R = np.repeat(np.array(radius, np.float32), groups)
    if neighborhood == "team":
        nb_lo, nb_hi = np.repeat([0, 5], groups), np.repeat([5, N], groups)
    else:
        nb_lo, nb_hi = np.zeros(N, np.int64), np.full(N, N)
    want = reference_features(
        pos, alive, hp, prev, last_rew, team, 2, N, row_R, nb_lo, nb_hi, k, a_max,
        np.float32(1 / 9), np.float32(1 / 200), slot_ranks(list(groups), n_food, order),
    )  # fmt: skip
    assert got["neighbor_mask"].any() and (~got["neighbor_mask"]).any()
    assert got["observation"][..., 4 + a_max :: 7].any()  # some observation slots are filled
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)


@pytest.mark.parametrize(
    "task, opts",
    [
        ("battle_gathering", {}),
        ("battle_gathering", dict(slot_order="ego")),
        ("predator_prey", dict(map_size=16, n_predator=12, n_prey=6)),
        ("battle", dict(neighborhood="all", radius=4)),
    ],
)
def test_env_output_matches_numpy_reference(task, opts):
    """Wiring check: every step's output of the env equals the numpy specification applied
    to the env's own state (deaths included on the small predator-prey map)."""
    from gamfq_trl.envs.features import reference_features

    env = make_env(task, num_envs=2, seed=5, max_steps=40, **opts)
    td = env.reset()
    N = sum(env.n_agents.values())
    sizes = [env.n_agents[g] for g in env.group_names]
    starts = np.cumsum([0, *sizes[:-1]])
    if env.task.neighborhood == "team":
        nb_lo, nb_hi = np.repeat(starts, sizes), np.repeat(starts + sizes, sizes)
    else:
        nb_lo, nb_hi = np.zeros(N, np.int64), np.full(N, N)
    row_R = np.repeat(np.array([env.radius[g] for g in env.group_names], np.float32), sizes)
    deaths = 0
    for a in _random_actions(env, 30, seed=2):
        for g, v in a.items():
            td[g, "action"] = v
        td = env.step(td)
        s = env.state_arrays()
        want = reference_features(
            s["position"], s["alive"], s["hp"], env._prev, env._last_rew, env._team, len(sizes),
            N, row_R, nb_lo, nb_hi, env._K, env._A, np.float32(1 / (env.task.map_size - 1)),
            np.float32(1 / env.task.reward_scale),
            tuple(np.stack([r[g] for g in env.group_names]) for r in (env._rank, env._unrank)),
        )  # fmt: skip
        for key, v in want.items():
            got = torch.cat([td["next", g, key] for g in env.group_names], 1).numpy()
            np.testing.assert_array_equal(got, v, err_msg=key)
        deaths += int(td["next", env.group_names[-1], "terminated"].sum())
        td = _mdp(env, td)
    if task == "predator_prey":
        assert deaths > 0


@pytest.mark.parametrize(
    "task, order", [*((t, "group") for t in TASKS), ("battle_gathering", "random")]
)
def test_world_state_round_trip_continues_exactly(task, order):
    """get_world_state mid-episode (worlds out of phase after partial resets), restored into a
    fresh env built with another seed: the rest of the rollout is identical (also when the
    group that moves first is drawn per step, ``action_order="random"``)."""
    kw = dict(num_envs=2, max_steps=15, view_grid=task == "battle", action_order=order)
    env = make_env(task, seed=5, **kw)
    acts = _random_actions(env, 50, seed=1)
    td = env.reset()
    for i, a in enumerate(acts[:23]):  # worlds end at step 15; world 1 reset below at 19
        for g, v in a.items():
            td[g, "action"] = v
        _, td = env.step_and_maybe_reset(td)
        if i == 18:
            td = env.reset(td.set("_reset", torch.tensor([[False], [True]])))
    state = env.get_world_state()
    carry = td.clone()
    other = make_env(task, seed=99, **kw)
    other.reset()
    other.set_world_state(state)
    ta, tb = td, carry
    for a in acts[23:]:
        for g, v in a.items():
            ta[g, "action"] = v
            tb[g, "action"] = v.clone()
        oa, ta = env.step_and_maybe_reset(ta)
        ob, tb = other.step_and_maybe_reset(tb)
        assert (oa == ob).all()
    assert all(
        (v == other.get_world_state()["arrays"][k]).all()
        for k, v in env.get_world_state()["arrays"].items()
    )


def test_reset_view_shows_both_teams():
    # the first observation's view grid used to be all zeros (cleared after it was read)
    env = make_env(task="battle", view_grid=True, seed=0, map_size=16, n_red=4, n_blue=4)
    td = env.reset()
    view = td["red", "view"][0]  # [n, C, H, W]: wall, own, own hp, enemy, enemy hp
    assert view[:, 1].sum() >= 4  # every agent sees at least itself
    assert view[:, 3].sum() > 0  # on a 16-cell map some red agent sees a blue one


@pytest.mark.parametrize(
    "task,extra", [("battle", 2), ("battle_gathering", 3), ("predator_prey", 2)]
)
def test_minimap_adds_one_channel_per_group(task, extra):
    plain = make_env(task=task, view_grid=True, seed=0).reset()
    mini = make_env(task=task, view_grid=True, minimap=True, seed=0).reset()
    for key in plain.keys(True, True):
        if key[-1] != "view":
            continue
        assert mini[key].shape[-3] == plain[key].shape[-3] + extra
        if key[0] == "prey":  # every prey starts with a predator in view: nothing to compare
            continue
        # channels: wall, then per group presence, hp (, minimap), own group first; a minimap
        # covers the whole map, so every agent sees the other team there, in view or not
        other_minimap = mini[key][0, :, 6].flatten(1)
        assert (other_minimap.sum(1) > 0).all()
        other_in_view = plain[key][0, :, 3].flatten(1)  # the other team's presence
        assert (other_in_view.sum(1) == 0).any()  # some agents do not see it without


@pytest.mark.parametrize("minimap", [False, True])
def test_view_blocks_in_group_order_for_every_team(minimap):
    # MAgent2 orders the other groups' channels cyclically from the observer (Battle-Gathering
    # blue saw "blue, food, red"): with one network for both teams, blue's enemy channel held
    # the food. Every team now sees: wall, itself, the other team, food.
    env = make_env(task="battle_gathering", view_grid=True, minimap=minimap, seed=0)
    td = env.reset()
    per = 3 if minimap else 2
    food = {tuple(p) for p in env._pos[0, env._N :].tolist()}
    for g, other in (("red", "blue"), ("blue", "red")):
        view, pos = td[g, "view"][0].numpy(), td[g, "position"][0].numpy()
        agents = {tuple(p) for p in td[other, "position"][0].numpy().tolist()}
        for block, where in ((1, agents), (2, food)):
            marked = [
                (pos[a, 0] + x - 6, pos[a, 1] + y - 6)
                for a in range(len(pos))
                for y, x in zip(*np.nonzero(view[a, 1 + per * block] > 0.5), strict=True)
            ]
            assert marked and all(cell in where for cell in marked), (g, block)


def _food_env():
    return make_env(
        task="battle_gathering", map_size=12, n_red=4, n_blue=4, n_food=1, food_hp=0.1,
        view_grid=True, minimap=True, seed=0, max_steps=300,
    )  # fmt: skip


def _until_the_food_is_eaten(env):
    """Random steps until two steps after the last food died: ``([T] steps, the step)``."""
    td, steps, eaten = env.reset(), [], None
    for t, a in enumerate(_random_actions(env, 300, seed=0)):
        for g, v in a.items():
            td[g, "action"] = v
        td = env.step(td)
        steps.append(td.clone())
        assert not td["next", "done"].any()
        if eaten is None and not env._alive[0, env._N :].any():
            eaten = t
        if eaten is not None and t == eaten + 2:
            return torch.cat(steps), eaten
        td = _mdp(env, td)
    raise AssertionError("the food was never eaten")


def test_empty_group_minimap_is_finite():
    # MAgent2 divides each group's minimap by its current size: once the last food of
    # Battle-Gathering is eaten that is 0 / 0, every view grid got a NaN channel, and a GAMFQ
    # run stopped with a NaN loss (episode 73 of a default minimap run)
    steps, eaten = _until_the_food_is_eaten(_food_env())
    for g in ("red", "blue"):
        assert (
            torch.isfinite(steps[g, "view"]).all()
            and torch.isfinite(steps["next", g, "view"]).all()
        )
    view = steps["next", "red", "view"][eaten + 1]  # [n, C, H, W]: food is group 3, channel 9
    alive = steps["next", "red", "mask"][eaten + 1]
    food_minimap = view[alive, 9].flatten(1)
    assert (food_minimap.sum(1) == 1).all()  # the food is gone: only the own-cell marker
    # the marker is where the agent's other minimaps have theirs (the density is shared)
    own = (view[alive, 3] - view[alive, 3].mean(0)).flatten(1)
    assert (food_minimap.argmax(1) == own.argmax(1)).all()


def test_gamfq_loss_is_finite_once_the_food_is_eaten():
    from gamfq_trl.algorithms import build_agent

    env = _food_env()
    steps, eaten = _until_the_food_is_eaten(env)
    torch.manual_seed(0)
    opts = {"hidden": 16, "gat_hidden": 16, "gat_heads": 2, "view_grid": True}
    agent = build_agent("gamfq", env, "red", opts)
    losses = agent.loss(steps[eaten:].select(*agent.loss.in_keys, strict=False))
    loss = sum(v for k, v in losses.items() if k.startswith("loss"))
    assert torch.isfinite(loss)
    loss.backward()
    assert all(torch.isfinite(p.grad).all() for p in agent.loss.parameters() if p.grad is not None)


def test_fill_empty_minimaps_leaves_finite_channels():
    from gamfq_trl.envs.batched import fill_empty_minimaps

    rng = np.random.default_rng(0)
    view = rng.random((5, 13, 13, 10), dtype=np.float32)
    view[..., 9] = np.nan  # the third group is empty
    pos = rng.integers(0, 28, (5, 2))
    before = view.copy()
    fill_empty_minimaps(view, pos, 28)
    assert np.isfinite(view).all()
    assert (view[..., :9] == before[..., :9]).all()
    assert (view[..., 9].sum((1, 2)) == 1).all()
    ys, xs = pos[:, 1] // 3, pos[:, 0] // 3  # scale ceil(28 / 13) = 3
    assert (view[np.arange(5), ys, xs, 9] == 1).all()
    finite = before.copy()
    finite[..., 9] = 0.5
    out = fill_empty_minimaps(finite.copy(), pos, 28)
    assert (out == finite).all()


def test_battle_training_default_pays_a_hit_more_than_magent2():
    """Battle's Hydra default per-hit reward (0.5, docs/learning.md "A larger per-hit reward";
    Battle-Gathering's too, "Battle-Gathering: five seeds at 0.5 and at 1.0"; predator-prey
    keeps its own rewards) reaches the engine: the first volley of four hits (no kill yet:
    hp 10, damage 2) pays each attacker the step, attack and hit rewards."""
    from conftest import compose_config

    hydra_default = compose_config(["env=battle"]).env.attack_opponent_reward
    assert hydra_default == 0.5
    assert compose_config(["env=battle_gathering"]).env.attack_opponent_reward == 0.5

    def first_volley(**rewards) -> torch.Tensor:
        roll = _fight(_Fight(map_size=12, n_red=4, n_blue=5, seed=0, **rewards), 1)
        return roll["next", "red", "reward"][0, 0, :, 0]

    magent2, default = first_volley(), first_volley(attack_opponent_reward=hydra_default)
    assert magent2 == pytest.approx([-0.005 - 0.1 + 0.2] * 4, abs=1e-5)
    assert default == pytest.approx([-0.005 - 0.1 + 0.5] * 4, abs=1e-5)


@pytest.mark.parametrize("seed", [0, 1])
def test_ego_slot_order_makes_mirror_states_look_alike(seed):
    """With ``slot_order="ego"`` a red agent's observation of a state equals the blue agent's
    observation of the state with the two teams swapped (one network shared by both teams
    reads the same input); with ``"column"`` crowded states with distance ties break that."""
    from gamfq_trl.envs.features import reference_features, slot_ranks

    rng = np.random.default_rng(seed)
    B, n, n_food, k, a_max = 4, 8, 5, 4, 6
    N, M = 2 * n, 2 * n + n_food
    alive = rng.random((B, M)) < 0.9
    pos = np.where(alive[..., None], rng.integers(0, 6, (B, M, 2)), -1).astype(np.int64)
    hp = np.where(alive, rng.random((B, M)), 0.0).astype(np.float32)
    prev = np.where(alive[:, :N], rng.integers(0, a_max, (B, N)), -1).astype(np.int64)
    last_rew = rng.normal(size=(B, N)).astype(np.float32)
    team = np.repeat(np.arange(3), [n, n, n_food]).astype(np.int64)
    swap = np.concatenate([np.arange(n, N), np.arange(n), np.arange(N, M)])  # blue, red, food
    nb_lo, nb_hi = np.repeat([0, n], n), np.repeat([n, N], n)
    consts = (team, 2, N, np.full(N, 6, np.float32), nb_lo, nb_hi, k, a_max)
    scales = (np.float32(1 / 9), np.float32(1 / 200))

    def leaves(order, perm):
        p, a, h = pos[:, perm], alive[:, perm], hp[:, perm]
        ranks = slot_ranks([n, n], n_food, order)
        return reference_features(
            p, a, h, prev[:, perm[:N]], last_rew[:, perm[:N]], *consts, *scales, ranks
        )

    for order, alike in (("ego", True), ("column", False)):
        plain, swapped = leaves(order, np.arange(M)), leaves(order, swap)
        for key in ("observation", "neighbor_index", "neighbor_mask"):
            same = np.array_equal(plain[key][:, :n], swapped[key][:, n:]) and np.array_equal(
                plain[key][:, n:], swapped[key][:, :n]
            )
            if alike or key == "observation":
                assert same == alike, (order, key)


def test_slot_order_option_is_checked_and_settable_per_group():
    """A bad ``slot_order`` is a one-line error; ``set_group_slot_order`` changes one team's
    observation slots and leaves the other team's as they were."""
    with pytest.raises(ValueError, match="slot_order='mirror' is not allowed"):
        make_env("battle", slot_order="mirror")
    opts = dict(map_size=12, n_red=16, n_blue=16, num_envs=2, seed=3, max_neighbors=8)
    plain, ego = make_env("battle", **opts), make_env("battle", **opts)
    ego.set_group_slot_order("red", "ego")
    with pytest.raises(ValueError, match="slot_order='x' is not allowed"):
        ego.set_group_slot_order("red", "x")
    a, b = plain.reset(), ego.reset()
    assert torch.equal(a["blue", "observation"], b["blue", "observation"])
    assert not torch.equal(a["red", "observation"], b["red", "observation"])
    assert torch.equal(a["red", "neighbor_index"], b["red", "neighbor_index"])  # team only


def test_action_order_random_draws_the_first_group_per_step_and_changes_contested_moves():
    """``action_order="random"``: a bad value is a one-line error; the first group is drawn
    per step (both groups first about equally often); on a crowded map the same actions give
    another rollout than group order (contested moves go to the other team at times)."""
    from gamfq_trl.envs.batched import _mix64

    with pytest.raises(ValueError, match="action_order='alternate' is not allowed"):
        make_env("battle", action_order="alternate")
    firsts = [_mix64(12345, t) % 2 for t in range(400)]
    assert 150 < sum(firsts) < 250
    opts = dict(map_size=12, n_red=16, n_blue=16, num_envs=2, seed=4, max_steps=30)
    envs = {o: make_env("battle", action_order=o, **opts) for o in ("group", "random")}
    tds = {o: e.reset() for o, e in envs.items()}
    assert torch.equal(tds["group"]["red", "position"], tds["random"]["red", "position"])
    moved_apart = False
    for a in _random_actions(envs["group"], 25, seed=3):
        for o, e in envs.items():
            for g, v in a.items():
                tds[o][g, "action"] = v.clone()
            _, tds[o] = e.step_and_maybe_reset(tds[o])
        moved_apart |= not torch.equal(
            tds["group"]["red", "position"], tds["random"]["red", "position"]
        )
    assert moved_apart
