"""The PettingZoo example: its transforms on the stock MAgent2 env, and a few updates."""

from __future__ import annotations

import importlib.util
import math

import pytest
import torch
from conftest import ROOT
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location(
        "pettingzoo_gamfq", ROOT / "examples" / "pettingzoo_gamfq.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_transforms_add_mean_field_inputs(example):
    base = example.make_env(map_size=15, max_cycles=10, seed=0)
    assert set(base.group_map) == {"predator", "prey"}
    env = TransformedEnv(base, Compose(*example.mean_field_transforms(base)))
    check_env_specs(env)
    td = env.rollout(8, break_when_any_done=False)
    for g, agents in base.group_map.items():
        n = len(agents)
        a = example.n_actions_of(base)[g]
        idx, nmask = td[g, "neighbor_index"], td[g, "neighbor_mask"]
        assert idx.shape == (8, n, n - 1)
        for j in range(n):  # every other teammate, never oneself
            assert sorted(idx[0, j].tolist()) == [i for i in range(n) if i != j]
        alive = td[g, "mask"]
        expected = torch.gather(alive.unsqueeze(-2).expand(-1, n, n), -1, idx) & alive[..., None]
        assert torch.equal(nmask, expected)
        assert td[g, "view"].shape[-3] == base.observation_spec[g, "observation"].shape[-1]
        prev = td[g, "prev_action"]
        assert prev.shape == (8, n, a)
        assert (prev[0] == 0).all(), "prev_action must be zeros at reset"
        one_hot = torch.nn.functional.one_hot(td[g, "action"], a).float() * alive[..., None]
        torch.testing.assert_close(td["next", g, "prev_action"], one_hot)
        torch.testing.assert_close(prev[1:], one_hot[:-1])
    env.close()


def test_example_trains(example):
    out = example.main(updates=3, frames_per_batch=20, batch_size=8, hidden=16)
    for g in ("predator", "prey"):
        assert len(out["losses"][g]) == 3
        assert all(math.isfinite(v) for v in out["losses"][g])
        assert out["param_change"][g] > 0
