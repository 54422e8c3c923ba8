"""Every algorithm of the registry on a tiny battle: the mean action it computes on a real
rollout (checked by hand), the loss going down on a fixed batch, checkpoint round trips, and
one tiny training episode per algorithm and task."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import pytest
import torch
from conftest import ROOT, compose_config, tiny
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential, set_interaction_type
from torchrl.envs import Compose, TransformedEnv

from gamfq_trl.algorithms import ALGORITHMS, GroupAgent, build_agent
from gamfq_trl.envs import make_env
from gamfq_trl.training import load_agents, read_checkpoint, save_checkpoint, train
from gamfq_trl.training.episode_stats import read_episode_log

ALGOS = sorted(ALGORITHMS)
GROUPS = ("red", "blue")
T = 6  # rollout steps
OPTIONS = {"hidden": 16, "lr": 1e-3, "epsilon_start": 0.3}
EXTRA = {
    "gamfq": {"gat_hidden": 16, "gat_heads": 2},
    "pomfq": {"dirichlet_samples": 20},
}


def options(name: str) -> dict:
    return {**OPTIONS, **EXTRA.get(name, {})}


def tiny_env():
    return make_env("battle", n_red=4, n_blue=4, map_size=16, max_steps=20, seed=0)


def build(name: str, env, seed: int = 0) -> dict[str, GroupAgent]:
    torch.manual_seed(seed)
    return {g: build_agent(name, env, g, options(name)) for g in GROUPS}


def rollout(name: str, seed: int = 0) -> tuple[dict[str, GroupAgent], TensorDictBase]:
    """``T`` steps of both groups' policies through the env with their primers."""
    base = tiny_env()
    agents = build(name, base, seed)
    primers = [p.clone() for a in agents.values() for p in a.primers]
    env = TransformedEnv(base, Compose(*primers)) if primers else base
    policy = TensorDictSequential(*[a.policy for a in agents.values()])
    with torch.no_grad():
        td = env.rollout(T, policy, break_when_any_done=False)
    assert td.shape == (1, T)
    return agents, td


def hand_mean_action(td: TensorDictBase, g: str, gate: torch.Tensor | None) -> torch.Tensor:
    """``sum_k w_jk prev_{idx_jk} / max(sum_k w_jk, 1)`` with loops, ``w = mask (* gate)``."""
    prev = td[g, "prev_action"]
    idx, mask = td[g, "neighbor_index"], td[g, "neighbor_mask"]
    out = torch.zeros_like(prev)
    B, TT, n, K = idx.shape
    for b in range(B):
        for t in range(TT):
            for j in range(n):
                total, count = torch.zeros(prev.shape[-1]), 0.0
                for k in range(K):
                    w = float(mask[b, t, j, k]) * (1.0 if gate is None else float(gate[b, t, j, k]))
                    total += w * prev[b, t, idx[b, t, j, k]]
                    count += w
                out[b, t, j] = total / max(count, 1.0)
    return out


@pytest.mark.parametrize("name", ALGOS)
def test_mean_action_matches_hand_computation(name):
    agents, td = rollout(name)
    for g in GROUPS:
        assert td[g, "neighbor_mask"].any(), "no neighbours in the rollout: the check is void"
        head_in = agents[g].value_network.module["q_head"].in_keys
        if name == "iql":
            assert (g, "mean_action") not in head_in
            assert (g, "mean_action") not in td.keys(True)
            continue
        assert (g, "mean_action") in head_in
        mean = td[g, "mean_action"]
        if name in ("mfq", "mfac"):
            torch.testing.assert_close(mean, hand_mean_action(td, g, None))
        elif name in ("gamfq", "gamfq_random_gate"):
            gate = td[g, "gate"]
            assert ((gate == 0) | (gate == 1)).all()
            assert not (gate.bool() & ~td[g, "neighbor_mask"]).any(), "gate kept a masked slot"
            assert (gate.bool() != td[g, "neighbor_mask"]).any(), "the gate dropped nobody"
            torch.testing.assert_close(mean, hand_mean_action(td, g, gate))
        elif name == "pomfq":
            seen = hand_mean_action(td, g, None)  # per-step mean; times the count gives the sum
            counts_now = seen * td[g, "neighbor_mask"].sum(-1, keepdim=True).clamp_min(1)
            running = counts_now.cumsum(1)  # counts accumulate over the episode
            torch.testing.assert_close(td["next", g, "dirichlet_counts"], running)
            torch.testing.assert_close(
                td[g, "dirichlet_counts"][:, 0], torch.zeros_like(running[:, 0])
            )
            torch.testing.assert_close(td[g, "dirichlet_counts"][:, 1:], running[:, :-1])
            # the mean of Dirichlet samples is a distribution near (counts + prior) / total
            torch.testing.assert_close(mean.sum(-1), torch.ones(mean.shape[:-1]))
            expected = (running + 1.0) / (running + 1.0).sum(-1, keepdim=True)
            assert (mean - expected).abs().max() < 0.2
        else:  # pragma: no cover - a new algorithm needs its check here
            pytest.fail(f"no mean-action check for algo {name!r}")


def total_loss(agent: GroupAgent, batch: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    """(the loss optimised, the loss checked): MFAC is checked on its critic."""
    out = agent.loss(batch)
    loss = sum(v for k, v in out.items() if k.startswith("loss"))
    critic = out.get("loss_critic", None)
    checked = critic if critic is not None else out["loss"]
    return loss, checked


@pytest.mark.parametrize("name", ALGOS)
def test_loss_decreases_on_fixed_batch(name):
    agents, td = rollout(name)
    batch = td.reshape(-1)
    agent = agents["red"]
    torch.manual_seed(123)
    _, before = total_loss(agent, batch)
    for _ in range(30):
        loss, _ = total_loss(agent, batch)
        assert torch.isfinite(loss)
        agent.optimizer.zero_grad()
        loss.backward()
        agent.optimizer.step()
    torch.manual_seed(123)  # same Gumbel / Dirichlet / gate noise as the first evaluation
    _, after = total_loss(agent, batch)
    assert after < before, f"{name}: loss {before.item():.5f} -> {after.item():.5f}"


@pytest.mark.parametrize("name", ALGOS)
def test_checkpoint_round_trip(name, tmp_path):
    agents, td = rollout(name)
    batch = td.reshape(-1)
    for agent in agents.values():  # a step, so optimizer and target states are non-trivial
        loss, _ = total_loss(agent, batch)
        agent.optimizer.zero_grad()
        loss.backward()
        agent.optimizer.step()
        if agent.target_updater is not None:
            agent.target_updater.step()
    path = save_checkpoint(tmp_path / "c.pt", agents, {"episodes": 7}, {"algo": {"name": name}})
    state = read_checkpoint(path)
    assert state["counters"]["episodes"] == 7
    fresh = build(name, tiny_env(), seed=99)
    load_agents(state, fresh)
    step = td[:, 2]
    for g in GROUPS:
        for (k, a), b in zip(
            agents[g].loss.state_dict().items(), fresh[g].loss.state_dict().values()
        ):
            torch.testing.assert_close(a, b, msg=f"{g} {k}")
        outs = []
        for net in (agents[g].value_network, fresh[g].value_network):
            torch.manual_seed(5)  # POMFQ and the random gate sample even when deterministic
            with set_interaction_type("deterministic"), torch.no_grad():
                outs.append(net(step.clone())[g, "action_value"])
        torch.testing.assert_close(outs[0], outs[1], rtol=0, atol=0)
        assert fresh[g].optimizer.state_dict()["state"], "optimizer state not restored"


def test_load_agents_missing_group_errors(tmp_path):
    env = tiny_env()
    agents = build("mfq", env)
    path = save_checkpoint(tmp_path / "c.pt", {"red": agents["red"]}, {}, {})
    with pytest.raises(ValueError, match=r"no group\(s\) \['blue'\]"):
        load_agents(read_checkpoint(path), agents)


def test_read_checkpoint_rejects_foreign_file(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable gamfq_trl checkpoint"):
        read_checkpoint(bad)


def test_unknown_algo_lists_valid_names():
    with pytest.raises(ValueError, match="unknown algo 'nope'") as err:
        build_agent("nope", tiny_env(), "red", {})
    for name in ALGOS:
        assert name in str(err.value)


@pytest.mark.parametrize("task", ["battle", "battle_gathering", "predator_prey"])
def test_one_episode_per_algo_and_task(task, tmp_path):
    for name in ALGOS:
        overrides = [*tiny(task), f"algo={name}", "algo.hidden=16", "train.episodes=1"]
        if name == "gamfq":
            overrides += ["algo.gat_hidden=16"]
        if name == "pomfq":
            overrides += ["algo.dirichlet_samples=10"]
        run_dir = tmp_path / name
        train(compose_config(overrides), run_dir)
        (rec,) = read_episode_log(run_dir / "episodes.jsonl")
        groups = ("predator", "prey") if task == "predator_prey" else GROUPS
        for g in groups:
            assert f"{g}/reward" in rec
            assert torch.isfinite(torch.tensor(rec[f"{g}/loss"])), (name, task, rec)
        assert (run_dir / "checkpoints" / "final.pt").is_file()


@pytest.mark.slow
def test_cli_multirun_every_algo(tmp_path):
    sweep = tmp_path / "sweep"
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "train.py"),
            "-m",
            f"algo={','.join(ALGOS)}",
            *tiny("battle"),
            "train.episodes=1",
            "algo.hidden=16",
            f"hydra.sweep.dir={sweep}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        env={
            "PATH": "/usr/bin:/bin",
            "OMP_NUM_THREADS": "1",
            "WANDB_MODE": "offline",
            "PYTHONPATH": str(ROOT),
        },
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    finals = sorted(sweep.glob("*/checkpoints/final.pt"))
    assert {read_checkpoint(f)["config"]["algo"]["name"] for f in finals} == set(ALGOS)


def test_neighborhood_all_reaches_the_algorithms():
    # the algorithms read env.neighborhood; the env used to have it only as env.task's, so
    # algo=mfq env.neighborhood=all indexed one group's actions with all-group indices
    from gamfq_trl.algorithms import gamfq
    from gamfq_trl.algorithms.base import prev_action_keys
    from gamfq_trl.envs import make_env

    env = make_env(task="predator_prey", neighborhood="all", seed=0, map_size=16,
                   n_predator=4, n_prey=2)  # fmt: skip
    assert env.neighborhood == "all"
    assert prev_action_keys(env, "prey") == [("predator", "prev_action"), ("prey", "prev_action")]
    with pytest.raises(ValueError, match="env.neighborhood=team"):
        gamfq.build(env, "prey", gamfq.GAMFQConfig())


def test_mfac_entropy_weight_follows_the_exploration_schedule():
    base = tiny_env()
    cfg = {"entropy_coef": 0.08, "entropy_coef_end": 0.01}
    agent = build_agent("mfac", base, "red", cfg)
    td = rollout("mfac")[1]
    agent.set_progress(0.0)
    start = agent.loss(td)
    assert agent.loss.entropy_coef == pytest.approx(0.08)
    torch.testing.assert_close(start["loss_entropy"], -0.08 * start["entropy"])
    agent.set_progress(0.5)
    assert agent.loss.entropy_coef == pytest.approx(0.045)
    agent.set_progress(3.0)  # past the schedule: the end value
    end = agent.loss(td)
    torch.testing.assert_close(end["loss_entropy"], -0.01 * end["entropy"])
    fixed = build_agent("mfac", base, "red", {"entropy_coef": 0.08, "entropy_coef_end": None})
    fixed.set_progress(1.0)
    assert fixed.loss.entropy_coef == pytest.approx(0.08)  # no end value: constant
    with pytest.raises(ValueError, match=r"algo.entropy_coef_end=-0.1 is not allowed"):
        build_agent("mfac", base, "red", {"entropy_coef_end": -0.1})


@pytest.mark.parametrize("detach", [False, True])
def test_mfac_actor_detach_state_keeps_the_policy_gradient_out_of_the_trunk(detach):
    base = tiny_env()
    td = rollout("mfac")[1]
    agent = build_agent("mfac", base, "red", {**options("mfac"), "actor_detach_state": detach})
    out = agent.loss(td)
    (out["loss_actor"] + out["loss_entropy"]).backward()
    params = dict(agent.loss.network_params.flatten_keys(".").items())
    trunk = {k: p for k, p in params.items() if "encoder" in k}
    actor = {k: p for k, p in params.items() if "actor_head" in k}
    assert trunk and actor
    trunk_grad = sum(float(p.grad.abs().sum()) for p in trunk.values() if p.grad is not None)
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.values())
    assert (trunk_grad == 0.0) == detach
    for p in params.values():
        p.grad = None
    agent.loss(td)["loss_critic"].backward()  # the critic trains the trunk either way
    assert sum(float(p.grad.abs().sum()) for p in trunk.values() if p.grad is not None) > 0


@pytest.mark.slow
def test_mfac_shared_trunk_washes_out_the_critics_hit_miss_gap():
    """docs/reproduction.md "MFAC": on uniform-play battle data the critic learns which attacks
    hit when trained alone or with the actor detached, not under the full loss through a
    shared trunk (scripts/mfac_critic_check.py; ~40 s of one core)."""
    spec = importlib.util.spec_from_file_location(
        "_mfac_check", ROOT / "scripts" / "mfac_critic_check.py"
    )
    check = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(check)
    gaps = {name: after for name, (_, after) in check.run_check(batches=4, epochs=2).items()}
    shared = max(gaps["full loss, shared trunk"], 1e-4)
    assert gaps["critic loss alone"] > 5 * shared
    assert gaps["full loss, actor detached"] > 5 * shared


@pytest.mark.parametrize("name", ["mfq", "mfac"])
def test_reward_scale_defaults_per_group_on_predator_prey(name):
    # one divisor for both groups (the prey kill, 100) left the prey's rewards (-1 per hit,
    # -0.5 on death) at 1/100 of the predators': each group now gets its own largest reward
    env = make_env(task="predator_prey", seed=0, map_size=16, n_predator=4, n_prey=2)
    losses = {g: build_agent(name, env, g, {}).loss for g in ("predator", "prey")}
    assert losses["predator"].reward_scale == pytest.approx(1 / 100)
    assert losses["prey"].reward_scale == pytest.approx(1.0)
    fixed = {g: build_agent(name, env, g, {"reward_scale": 0.5}).loss for g in ("predator", "prey")}
    assert {g: loss.reward_scale for g, loss in fixed.items()} == {"predator": 0.5, "prey": 0.5}
    battle = make_env(task="battle", seed=0, map_size=16, n_red=4, n_blue=4, kill_reward=5.0)
    assert build_agent(name, battle, "red", {}).loss.reward_scale == pytest.approx(0.2)
