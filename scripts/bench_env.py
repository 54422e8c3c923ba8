"""Benchmark env steps/s: raw PettingZoo loop vs torchrl PettingZooWrapper vs our make_env.

All three step the same task with the same pre-drawn random actions; each is warmed up, then
the repeats of all of them are interleaved (raw, wrapper, ours, raw, ...) and each keeps its
best, so a burst of load on a shared machine does not skew one side of a ratio. Our env is driven like torchrl's collector does
(``step_and_maybe_reset``); with ``num_envs`` worlds a call counts ``num_envs`` world steps.

    python scripts/bench_env.py                      # battle 25 v 25 map 28, + 81 v 81, + num_envs=8
    python scripts/bench_env.py --steps 2000 --repeats 5 --task predator_prey --no-extra
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Callable

import numpy as np
import torch

from gamfq_trl.envs import make_env, make_pettingzoo_env

warnings.filterwarnings("ignore")


Runner = Callable[[int], None]


def interleaved(benches: dict[str, tuple[Runner, int, int, int]], repeats: int) -> dict:
    """Steps/s of each ``name: (run, steps, warmup, world_steps_per_step)``, best of
    ``repeats`` rounds that each time every runner once, in turn."""
    best = dict.fromkeys(benches, float("inf"))
    for run, _, warmup, _ in benches.values():
        run(warmup)
    for _ in range(repeats):
        for name, (run, steps, _, _) in benches.items():
            t0 = time.perf_counter()
            run(steps)
            best[name] = min(best[name], time.perf_counter() - t0)
    return {name: benches[name][1] * benches[name][3] / best[name] for name in benches}


def bench_raw(task: str, acts: np.ndarray, overrides: dict) -> Runner:
    """Plain PettingZoo parallel loop over our ParallelEnv (dict per agent)."""
    env = make_pettingzoo_env(task, seed=0, **overrides)
    env.reset(seed=0)
    names = env.possible_agents
    state = {"t": 0}

    def run(n: int) -> None:
        for _ in range(n):
            row = acts[state["t"] % len(acts)]
            state["t"] += 1
            env.step({a: int(row[i]) for i, a in enumerate(names) if a in env.agents})
            if not env.agents:
                env.reset()

    return run


def _torch_actions(acts: np.ndarray, groups: dict[str, int], num_envs: int | None):
    out, lo = [], 0
    per = {}
    for g, n in groups.items():
        per[g] = torch.from_numpy(acts[:, lo : lo + n].astype(np.int64))
        lo += n
    for t in range(len(acts)):
        d = {}
        for g, v in per.items():
            d[g] = v[t].expand(num_envs, -1).clone() if num_envs else v[t].clone()
        out.append(d)
    return out


def _td_loop(env, actions):
    state = {"td": env.reset(), "t": 0}

    def run(n: int) -> None:
        td = state["td"]
        for _ in range(n):
            for g, v in actions[state["t"] % len(actions)].items():
                td[g, "action"] = v
            state["t"] += 1
            _, td = env.step_and_maybe_reset(td)
        state["td"] = td

    return run


def bench_wrapper(task: str, acts: np.ndarray, overrides: dict) -> Runner:
    """torchrl PettingZooWrapper(use_mask=True, done_on_any=False) over our ParallelEnv."""
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    env = PettingZooWrapper(
        make_pettingzoo_env(task, seed=0, **overrides), use_mask=True, done_on_any=False
    )
    groups = {g: len(a) for g, a in env.group_map.items()}
    return _td_loop(env, _torch_actions(acts, groups, None))


def bench_ours(task: str, acts: np.ndarray, overrides: dict, num_envs: int = 1) -> Runner:
    """Our batched env (one call steps ``num_envs`` worlds)."""
    env = make_env(task, seed=0, num_envs=num_envs, **overrides)
    return _td_loop(env, _torch_actions(acts, env.n_agents, num_envs))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="battle")
    p.add_argument("--steps", type=int, default=1000, help="timed steps per repeat")
    p.add_argument("--wrapper-steps", type=int, default=100, help="timed steps (wrapper)")
    p.add_argument("--warmup", type=int, default=300)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--no-extra", action="store_true", help="skip 81 v 81 and num_envs=8")
    args = p.parse_args()
    torch.set_num_threads(args.threads)

    def acts_for(overrides: dict) -> np.ndarray:
        env = make_env(args.task, seed=0, **overrides)
        n = sum(env.n_agents.values())
        return np.random.default_rng(0).integers(0, 21, size=(2000, n))

    S, W = args.steps, args.warmup
    acts = acts_for({})
    r = interleaved(
        {
            "raw": (bench_raw(args.task, acts, {}), S, W, 1),
            "wrapper": (bench_wrapper(args.task, acts, {}), args.wrapper_steps, min(W, 30), 1),
            "ours": (bench_ours(args.task, acts, {}), S, W, 1),
        },
        args.repeats,
    )
    raw, wrap, ours = r["raw"], r["wrapper"], r["ours"]
    print(f"{args.task} default sizes ({acts.shape[1]} agents):")
    print(f"  raw PettingZoo loop      {raw:9.0f} steps/s")
    print(f"  torchrl PettingZooWrapper{wrap:9.0f} steps/s")
    print(f"  ours (make_env)          {ours:9.0f} steps/s")
    print(f"  ours/raw = {ours / raw:.2f}   ours/wrapper = {ours / wrap:.1f}")
    if args.no_extra or args.task != "battle":
        return
    big = dict(map_size=45, n_red=81, n_blue=81)
    acts_big = acts_for(big)
    r = interleaved(
        {
            "raw": (bench_raw(args.task, acts_big, big), S // 2, W // 2, 1),
            "ours": (bench_ours(args.task, acts_big, big), S // 2, W // 2, 1),
            "ours1": (bench_ours(args.task, acts, {}), S, W, 1),
            "ours8": (bench_ours(args.task, acts, {}, num_envs=8), S // 8, W // 8, 8),
        },
        args.repeats,
    )
    print("battle 81 v 81, map 45:")
    print(
        f"  raw {r['raw']:.0f} steps/s, ours {r['ours']:.0f} steps/s, ours/raw = {r['ours'] / r['raw']:.2f}"
    )
    print(
        f"battle 25 v 25, num_envs=8: ours {r['ours8']:.0f} world-steps/s "
        f"({r['ours8'] / r['ours1']:.2f}x 1 env, {r['ours1']:.0f})"
    )


if __name__ == "__main__":
    main()
