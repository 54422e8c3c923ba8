"""The PettingZoo example: public names only, its env's mean-field inputs, a few updates."""

from __future__ import annotations

import ast
import importlib.util
import math
import re
import subprocess
import sys
import time

import pytest
import torch
from conftest import ROOT
from torchrl.envs.utils import check_env_specs

import gamfq_trl.modules
import gamfq_trl.objectives
import gamfq_trl.transforms

EXAMPLE = ROOT / "examples" / "pettingzoo_gamfq.py"
PUBLIC = {
    "gamfq_trl.modules": set(gamfq_trl.modules.__all__),
    "gamfq_trl.objectives": set(gamfq_trl.objectives.__all__),
    "gamfq_trl.transforms": set(gamfq_trl.transforms.__all__),
}


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("pettingzoo_gamfq", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_example_uses_only_public_names():
    """Every gamfq_trl import is a public name of modules / objectives / transforms, and the
    example defines no transform or module class of its own."""
    tree = ast.parse(EXAMPLE.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module.startswith("gamfq_trl"):
            assert node.module in PUBLIC, node.module
            assert {a.name for a in node.names} <= PUBLIC[node.module], node.module
        if isinstance(node, ast.Import):
            assert not any(a.name.startswith("gamfq_trl") for a in node.names)
        assert not isinstance(node, ast.ClassDef), f"class {node.name} in the example"


def test_example_env_has_mean_field_inputs(example):
    env = example.make_env(map_size=15, max_cycles=10, seed=0)
    assert set(env.group_map) == {"predator", "prey"}
    check_env_specs(env)
    td = env.rollout(8, break_when_any_done=False)
    for g, agents in env.group_map.items():
        n = len(agents)
        assert td[g, "neighbor_index"].shape == td[g, "neighbor_mask"].shape == (8, n, 4)
        assert ((td[g, "neighbor_index"] >= 0) & (td[g, "neighbor_index"] < n)).all()
        assert td[g, "view"].shape[-3] == env.observation_spec[g, "observation"].shape[-1]
        a = gamfq_trl.transforms.n_actions_of(env)[g]
        assert (td[g, "prev_action"][0] == 0).all(), "prev_action must be zeros at reset"
        one_hot = torch.nn.functional.one_hot(td[g, "action"], a).float() * td[g, "mask"][..., None]
        torch.testing.assert_close(td[g, "prev_action"][1:], one_hot[:-1])
    env.close()


def test_example_trains(example):
    out = example.main(
        batches=3, frames_per_batch=20, updates_per_batch=2, batch_size=8, eval_episodes=1
    )
    for g in ("predator", "prey"):
        assert len(out["losses"][g]) == 6
        assert all(math.isfinite(v) for v in out["losses"][g])
        assert out["param_change"][g] > 0
    assert torch.get_num_threads() == 1


def learned(before: float, after: float) -> bool:
    """Greedy prey tagged per predator per step: clearly more after training than before
    (measured: 0.003 -> 0.036 for seed 0, 0.006 -> 0.066 for seed 1)."""
    return after > 2 * before + 0.01


@pytest.mark.slow
def test_example_default_run_within_a_minute_and_learns():
    """``python examples/pettingzoo_gamfq.py`` as a user runs it: <= 60 s with the defaults,
    and its greedy predators tag clearly more prey after training than before."""
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, str(EXAMPLE)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT), "HOME": str(ROOT)},
    )
    seconds = time.perf_counter() - start
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "predator: loss" in proc.stdout
    assert seconds <= 60, f"{seconds:.0f} s"
    found = re.search(
        r"per predator per step ([\d.]+) before training, ([\d.]+) after", proc.stdout
    )
    assert found, proc.stdout
    before, after = float(found[1]), float(found[2])
    assert learned(before, after), f"{before} -> {after}"


@pytest.mark.slow
def test_example_learns_with_another_seed(example):
    out = example.main(seed=1)
    before, after = out["greedy_before"]["predator"], out["greedy_after"]["predator"]
    assert learned(before, after), f"{before} -> {after}"
