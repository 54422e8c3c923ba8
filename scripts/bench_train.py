"""Training-speed benchmark: GAMFQ against the same pipeline with plain all-neighbour
averaging (MFQ), measured side by side in one run.

    python scripts/bench_train.py                   # battle 25 v 25, default train settings
    python scripts/bench_train.py --steps 300 --updates 30 --threads 2

For each algorithm it times (1) acting: world steps/s of env + both groups' policies, and
(2) learning: agent-samples/s of one mini-batch update of every group (``batch_size`` world
steps x alive agents of all groups). Timings are interleaved between the two pipelines and the
best of ``--repeats`` is kept. It then projects one episode's wall time with the default schedule
(``replay_ratio * L / batch_size`` mini-batches per group for an episode of L steps) and a
2000-episode self-play run, and prints the GAMFQ / MFQ ratios.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictSequential
from torchrl.envs import Compose, TransformedEnv

from gamfq_trl.algorithms import build_agent
from gamfq_trl.envs import make_env
from gamfq_trl.training.config import TrainConfig


def training_config(overrides: list[str]):
    """The config ``scripts/train.py`` would run with ``overrides`` (the training defaults)."""
    from hydra import compose, initialize_config_dir

    from gamfq_trl.training.config import register_configs

    register_configs()
    with initialize_config_dir(
        config_dir=str(Path(__file__).parents[1] / "conf"), version_base="1.3"
    ):
        return compose("config", overrides=overrides)


def build(algo: str, task: str) -> dict:
    """Env, agents and acting policy of ``algo`` (both groups)."""
    torch.manual_seed(0)
    cfg = training_config([f"algo={algo}", f"env={task}"])
    opts = OmegaConf.to_container(cfg.algo, resolve=True)
    opts.pop("name")
    base = make_env(task, seed=0, max_steps=10_000, view_grid=bool(cfg.env.view_grid))
    agents = {g: build_agent(algo, base, g, opts) for g in base.group_names}
    env = TransformedEnv(base, Compose(*[p.clone() for a in agents.values() for p in a.primers]))
    policy = TensorDictSequential(*[a.policy for a in agents.values()])
    with torch.no_grad():
        data = env.rollout(50, policy, break_when_any_done=False)  # warm-up
    return {
        "env": env,
        "agents": agents,
        "policy": policy,
        "data": data,
        "groups": base.group_names,
    }


def time_acting(p: dict, steps: int) -> float:
    """Seconds for ``steps`` world steps of env + policies."""
    with torch.no_grad():
        t0 = time.perf_counter()
        p["data"] = p["env"].rollout(steps, p["policy"], break_when_any_done=False)
        return time.perf_counter() - t0


def loss_sum(terms: dict) -> torch.Tensor:
    """What the training loop minimises: the sum of the ``loss*`` entries."""
    return sum(v for k, v in terms.items() if k.startswith("loss"))


def time_update(p: dict, batch_size: int, updates: int) -> float:
    """Seconds for one mini-batch update of every group (mean over ``updates``)."""
    flat = p["data"].reshape(-1)
    total = 0.0
    for agent in p["agents"].values():
        sample = flat[:batch_size].select(*agent.loss.in_keys, strict=False)
        loss_sum(agent.loss(sample)).backward()  # warm-up
        t0 = time.perf_counter()
        for _ in range(updates):
            loss = loss_sum(agent.loss(sample))
            agent.optimizer.zero_grad()
            loss.backward()
            agent.optimizer.step()
            agent.target_updater.step()
        total += (time.perf_counter() - t0) / updates
    return total


def main() -> None:
    defaults = TrainConfig()
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="battle")
    parser.add_argument("--steps", type=int, default=200, help="acting steps per timing")
    parser.add_argument("--updates", type=int, default=20, help="updates per timing")
    parser.add_argument("--batch-size", type=int, default=defaults.batch_size)
    parser.add_argument("--replay-ratio", type=float, default=defaults.replay_ratio)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3, help="interleaved timings, best kept")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    algos = ("gamfq", "mfq")
    pipes = {a: build(a, args.task) for a in algos}
    acting = dict.fromkeys(algos, float("inf"))
    update = dict.fromkeys(algos, float("inf"))
    for _ in range(args.repeats):  # interleaved, best of N: the machine is noisy
        for a in algos:
            acting[a] = min(acting[a], time_acting(pipes[a], args.steps))
            update[a] = min(update[a], time_update(pipes[a], args.batch_size, args.updates))
    res = {}
    for a in algos:
        flat = pipes[a]["data"].reshape(-1)
        groups = pipes[a]["groups"]
        alive = float(sum(flat.get((g, "mask")).sum() for g in groups)) / flat.numel()
        r = {"acting_steps_s": args.steps / acting[a]}
        r["agent_samples_s"] = args.batch_size * alive / update[a]
        for length in (500, 100):
            n_updates = args.replay_ratio * length / args.batch_size
            r[f"episode_s_L{length}"] = length / r["acting_steps_s"] + n_updates * update[a]
        res[a] = r
    print(
        f"task={args.task} batch_size={args.batch_size} replay_ratio={args.replay_ratio} threads={args.threads}"
    )
    print(f"{'':24s}{'gamfq':>12s}{'mfq':>12s}{'gamfq/mfq':>12s}")
    rows = [
        ("acting world steps/s", "acting_steps_s"),
        ("train agent-samples/s", "agent_samples_s"),
        ("episode s (L=500)", "episode_s_L500"),
        ("episode s (L=100)", "episode_s_L100"),
    ]
    for label, key in rows:
        g, m = res["gamfq"][key], res["mfq"][key]
        print(f"{label:24s}{g:12.1f}{m:12.1f}{g / m:12.2f}")
    for length in (500, 100):
        hours = 2000 * res["gamfq"][f"episode_s_L{length}"] / 3600
        print(f"2000-episode GAMFQ self-play, all episodes L={length}: {hours:.2f} h projected")


if __name__ == "__main__":
    main()
