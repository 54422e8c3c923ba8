"""Benchmark env steps/s: raw PettingZoo loop vs torchrl PettingZooWrapper vs our make_env.

All three step the same task with the same pre-drawn random actions; each is warmed up and
timed best-of-``--repeats``. Our env is driven like torchrl's collector does
(``step_and_maybe_reset``); with ``num_envs`` worlds a call counts ``num_envs`` world steps.

    python scripts/bench_env.py                      # battle 25 v 25 map 28, + 81 v 81, + num_envs=8
    python scripts/bench_env.py --steps 2000 --repeats 5 --task predator_prey --no-extra
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
import torch

from gamfq_trl.envs import make_env, make_pettingzoo_env

warnings.filterwarnings("ignore")


def _best(fn, steps: int, warmup: int, repeats: int) -> float:
    fn(warmup)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(steps)
        best = min(best, time.perf_counter() - t0)
    return steps / best


def bench_raw(task: str, acts: np.ndarray, overrides: dict, **kw) -> float:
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

    return _best(run, **kw)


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


def bench_wrapper(task: str, acts: np.ndarray, overrides: dict, **kw) -> float:
    """torchrl PettingZooWrapper(use_mask=True, done_on_any=False) over our ParallelEnv."""
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    env = PettingZooWrapper(
        make_pettingzoo_env(task, seed=0, **overrides), use_mask=True, done_on_any=False
    )
    groups = {g: len(a) for g, a in env.group_map.items()}
    return _best(_td_loop(env, _torch_actions(acts, groups, None)), **kw)


def bench_ours(task: str, acts: np.ndarray, overrides: dict, num_envs: int = 1, **kw) -> float:
    """Our batched env; returns world steps/s."""
    env = make_env(task, seed=0, num_envs=num_envs, **overrides)
    actions = _torch_actions(acts, env.n_agents, num_envs)
    return num_envs * _best(_td_loop(env, actions), **kw)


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

    kw = dict(steps=args.steps, warmup=args.warmup, repeats=args.repeats)
    base: dict = {}
    acts = acts_for(base)
    raw = bench_raw(args.task, acts, base, **kw)
    wrap = bench_wrapper(
        args.task,
        acts,
        base,
        steps=args.wrapper_steps,
        warmup=min(args.warmup, 30),
        repeats=args.repeats,
    )
    ours = bench_ours(args.task, acts, base, **kw)
    print(f"{args.task} default sizes ({'x'.join(map(str, [acts.shape[1]]))} agents):")
    print(f"  raw PettingZoo loop      {raw:9.0f} steps/s")
    print(f"  torchrl PettingZooWrapper{wrap:9.0f} steps/s")
    print(f"  ours (make_env)          {ours:9.0f} steps/s")
    print(f"  ours/raw = {ours / raw:.2f}   ours/wrapper = {ours / wrap:.1f}")
    if args.no_extra or args.task != "battle":
        return
    big = dict(map_size=45, n_red=81, n_blue=81)
    acts_big = acts_for(big)
    kw_big = dict(steps=max(args.steps // 2, 1), warmup=args.warmup // 2, repeats=args.repeats)
    raw_b = bench_raw(args.task, acts_big, big, **kw_big)
    ours_b = bench_ours(args.task, acts_big, big, **kw_big)
    print("battle 81 v 81, map 45:")
    print(f"  raw {raw_b:.0f} steps/s, ours {ours_b:.0f} steps/s, ours/raw = {ours_b / raw_b:.2f}")
    kw8 = dict(steps=max(args.steps // 8, 1), warmup=args.warmup // 8, repeats=args.repeats)
    ours8 = bench_ours(args.task, acts, base, num_envs=8, **kw8)
    print(f"battle 25 v 25, num_envs=8: ours {ours8:.0f} world-steps/s ({ours8 / ours:.2f}x 1 env)")


if __name__ == "__main__":
    main()
