"""gamfq_trl.transforms: the same neighbourhoods as the batched env, specs, resets, errors."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import PettingZooWrapper, TransformedEnv
from torchrl.envs.utils import check_env_specs

from gamfq_trl.envs import make_env
from gamfq_trl.transforms import (
    MAgentMinimapPosition,
    NeighborhoodTransform,
    PreviousActionOneHot,
    mean_field_transforms,
    n_actions_of,
    neighbors_within_radius,
)


def _random_rollout(env, steps: int, seed: int = 0):
    """A rollout of uniformly random actions (deaths included on a crowded small map)."""
    torch.manual_seed(seed)
    return env.rollout(steps, break_when_any_done=False)


@pytest.mark.parametrize(
    ("task", "overrides"),
    [
        ("battle", {"n_red": 12, "n_blue": 12, "map_size": 12, "radius": 4, "hp": 2.0}),
        ("battle", {"n_red": 8, "n_blue": 10, "map_size": 12, "neighborhood": "all", "hp": 2.0}),
        ("battle_gathering", {"n_red": 8, "n_blue": 8, "n_food": 20, "map_size": 14, "hp": 2.0}),
        ("predator_prey", {"n_predator": 8, "n_prey": 12, "map_size": 14, "radius": 30}),
    ],
)
def test_transform_matches_batched_env(task, overrides):
    """On the batched env's own states (positions, alive masks, per-group radii), the
    transform writes exactly the env's numba-computed neighbour index and mask."""
    env = make_env(task, num_envs=3, seed=1, max_steps=40, max_neighbors=6, **overrides)
    groups = list(env.group_names)
    if task == "battle" and "radius" in overrides:
        env.set_group_radius("blue", 2)  # per-group radii
    td = _random_rollout(env, 40)
    deaths = sum(int((~td["next", g, "mask"]).sum()) for g in groups)
    assert deaths > 0, "the check needs dead agents"
    t = NeighborhoodTransform(
        dict(env.radius),
        env.task.max_neighbors,
        groups=groups,
        neighborhood=env.task.neighborhood,
        index_key="index_t",
        neighbor_mask_key="mask_t",
    )
    for sub in (td, td["next"]):
        out = t(sub.clone())
        for g in groups:
            assert torch.equal(out[g, "index_t"], sub[g, "neighbor_index"]), g
            assert torch.equal(out[g, "mask_t"], sub[g, "neighbor_mask"]), g
    assert any(td[g, "neighbor_mask"].any() for g in groups)
    env.close()


def test_neighbors_within_radius_rule():
    """Nearest first, ties by index, strict radius, dead agents excluded and neighbourless,
    padding with the own index; more slots than agents."""
    pos = torch.tensor([[0, 0], [0, 2], [2, 0], [1, 0], [0, 1]])
    alive = torch.tensor([True, True, True, True, False])
    idx, mask = neighbors_within_radius(pos, alive, radius=3, max_neighbors=6)
    assert idx.shape == mask.shape == (5, 6)
    assert idx[0].tolist() == [3, 1, 2, 0, 0, 0]  # d=1 (3), d=2 ties (1, 2) by index
    assert mask[0].tolist() == [True, True, True, False, False, False]
    assert idx[1].tolist() == [0, 1, 1, 1, 1, 1]  # (0,2): (1,0) and (2,0) are >= R away
    assert mask[1].tolist() == [True, False, False, False, False, False]
    assert not mask[4].any() and (idx[4] == 4).all()  # dead: no neighbours, own index
    assert ((idx >= 0) & (idx < 5)).all()


@pytest.mark.parametrize("bad", [{"max_neighbors": 0}, {"radius": 0}, {"neighborhood": "x"}])
def test_neighborhood_bad_arguments(bad):
    kwargs = {"radius": 3, "max_neighbors": 2, "groups": ["red"], **bad}
    with pytest.raises(ValueError, match=next(iter(bad))):
        NeighborhoodTransform(**kwargs)


def test_previous_action_handles_one_hot_and_missing_mask():
    t = PreviousActionOneHot({"red": 3})
    td = TensorDict({"red": {"action": torch.eye(3)[[1, 2]], "mask": torch.tensor([1, 1]) > 0}})
    out = t._step(td, TensorDict({"red": {}}))
    assert torch.equal(out["red", "prev_action"], torch.eye(3)[[1, 2]])
    with pytest.raises(ValueError, match="use_mask=True"):
        t._reset(TensorDict(), TensorDict({"red": {"observation": torch.zeros(2, 4)}}))


def _stock_env(map_size: int = 15, max_cycles: int = 12, seed: int = 0) -> PettingZooWrapper:
    from magent2.environments import battle_v4

    pz = battle_v4.parallel_env(map_size=map_size, max_cycles=max_cycles, minimap_mode=True)
    env = PettingZooWrapper(pz, use_mask=True, done_on_any=False)
    env.set_seed(seed)
    return env


def test_stock_magent2_env_transforms():
    """On a stock PettingZoo MAgent2 env: the specs hold, positions are the engine's,
    neighbourhoods follow the rule, prev_action is zeros at reset then the last action."""
    base = _stock_env()
    groups = list(base.group_map)
    env = TransformedEnv(base, mean_field_transforms(base, radius=5, max_neighbors=4, map_size=15))
    check_env_specs(env)
    td = env.rollout(10, break_when_any_done=False)
    engine = base._env.env  # the magent2 GridWorld
    handles = engine.get_handles()
    last = td[-1]["next"]
    first = 0  # engine agent ids run over the groups in order
    for h, g in zip(handles, groups, strict=True):
        pos = torch.as_tensor(engine.get_pos(h)).long()
        alive_ids = torch.as_tensor(engine.get_agent_id(h)) - first
        assert torch.equal(last[g, "position"][alive_ids], pos), g
        first += len(base.group_map[g])
    for g in groups:
        a = n_actions_of(base)[g]
        assert (td[g, "prev_action"][0] == 0).all()
        acted = td[g, "mask"][..., None]
        one_hot = torch.nn.functional.one_hot(td[g, "action"], a).float() * acted
        assert torch.equal(td["next", g, "prev_action"], one_hot)
        idx, mask = neighbors_within_radius(td[g, "position"], td[g, "mask"], 5, 4)
        assert torch.equal(td[g, "neighbor_index"], idx)
        assert torch.equal(td[g, "neighbor_mask"], mask)
        assert td[g, "view"].shape[-3:] == (9, 13, 13)
    env.close()


def test_minimap_position_needs_mask():
    t = MAgentMinimapPosition(15, groups=["red"])
    with pytest.raises(ValueError, match="use_mask=True"):
        t(TensorDict({"red": {"observation": torch.zeros(2, 13, 13, 9)}}))
