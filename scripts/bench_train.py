"""Training-speed benchmark: GAMFQ against the same pipeline with plain all-neighbour
averaging (MFQ), measured side by side in one run.

    python scripts/bench_train.py                   # battle 25 v 25, default train settings
    python scripts/bench_train.py --steps 300 --updates 30 --threads 2

For each algorithm it times (1) acting: world steps/s of env + both groups' policies, and
(2) learning: agent-samples/s of one mini-batch update per group (``batch_size`` world steps
x alive agents). It then projects one episode's wall time with the default schedule
(``replay_ratio * L / batch_size`` mini-batches per group for an episode of L steps) and a
2000-episode self-play run, and prints the GAMFQ / MFQ ratios.
"""

from __future__ import annotations

import argparse
import time

import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictSequential
from torchrl.envs import Compose, TransformedEnv

from gamfq_trl.algorithms import build_agent
from gamfq_trl.envs import make_env
from gamfq_trl.training.config import TrainConfig


def bench_algo(algo: str, args: argparse.Namespace) -> dict[str, float]:
    """Acting steps/s and update time for ``algo``."""
    torch.manual_seed(0)
    opts = OmegaConf.to_container(OmegaConf.load(f"conf/algo/{algo}.yaml"))
    opts.pop("name")
    base = make_env(args.task, seed=0, max_steps=10_000)
    agents = {g: build_agent(algo, base, g, opts) for g in base.group_names}
    env = TransformedEnv(base, Compose(*[p.clone() for a in agents.values() for p in a.primers]))
    policy = TensorDictSequential(*[a.policy for a in agents.values()])
    with torch.no_grad():
        env.rollout(50, policy, break_when_any_done=False)  # warm-up
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            data = env.rollout(args.steps, policy, break_when_any_done=False)
            best = min(best, time.perf_counter() - t0)
    acting = args.steps / best
    flat = data.reshape(-1)
    alive = float(sum(flat.get((g, "mask")).sum() for g in base.group_names)) / flat.numel()
    times = []
    for agent in agents.values():
        sample = flat[: args.batch_size].select(*agent.loss.in_keys, strict=False)
        for _ in range(3):
            agent.loss(sample)["loss"].backward()
        t0 = time.perf_counter()
        for _ in range(args.updates):
            loss = agent.loss(sample)["loss"]
            agent.optimizer.zero_grad()
            loss.backward()
            agent.optimizer.step()
            agent.target_updater.step()
        times.append((time.perf_counter() - t0) / args.updates)
    update = sum(times)  # one mini-batch for every group
    samples = args.batch_size * alive / len(agents)  # agent-samples per group mini-batch
    out = {
        "acting_steps_s": acting,
        "update_s": update,
        "agent_samples_s": samples / (update / len(agents)),
    }
    for length in (500, 100):
        n_updates = args.replay_ratio * length / args.batch_size
        out[f"episode_s_L{length}"] = length / acting + n_updates * update
    return out


def main() -> None:
    defaults = TrainConfig()
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="battle")
    parser.add_argument("--steps", type=int, default=200, help="acting steps per timing")
    parser.add_argument("--updates", type=int, default=20, help="updates per timing")
    parser.add_argument("--batch-size", type=int, default=defaults.batch_size)
    parser.add_argument("--replay-ratio", type=float, default=defaults.replay_ratio)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    res = {algo: bench_algo(algo, args) for algo in ("gamfq", "mfq")}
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
