"""Training-speed benchmark: GAMFQ against the same pipeline with plain all-neighbour
averaging (MFQ), measured side by side in one run.

    python scripts/bench_train.py                   # battle 25 v 25, default train settings
    python scripts/bench_train.py --steps 300 --updates 30 --threads 2
    python scripts/bench_train.py --scale           # + battle 81 v 81 (map 45), 256 v 256 (map 80)
    python scripts/bench_train.py --num-envs 4      # acting on 4 worlds per step (env.num_envs)
    python scripts/bench_train.py --joint-acting    # both teams in one pass (train.joint_acting)
    python scripts/bench_train.py --algos pomfq,pomfq:resample_mean_action=true  # any algos
    python scripts/bench_train.py --floor           # + what the matrix products alone cost


For each algorithm it times (1) acting: world steps/s of env + both groups' policies, and
(2) learning: agent-samples/s of one mini-batch update of every group (``batch_size`` world
steps x alive agents of all groups). Timings are interleaved between the two pipelines and the
best of ``--repeats`` is kept. It then projects one episode's wall time with the default schedule
(``replay_ratio * L / batch_size`` mini-batches per group for an episode of L steps) and a
2000-episode self-play run, and prints the GAMFQ / MFQ ratios. ``--num-envs N`` steps N worlds
together when acting (``env.num_envs``: N times the agents per policy forward); world steps/s
then count every world's step. ``--algos`` times other pipelines side by side (one column
each, no ratio; ``name:option=value;option=value`` sets ``algo.option``, e.g. POMFQ with
its old resampling loss).

``--scale`` adds larger battles (:data:`SCALE_POINTS`, fewer steps and updates per timing):
agent-steps/s of acting (world steps x alive agents of both teams) and agent-samples/s of
training for both pipelines, and the cost per agent-step relative to 25 v 25.

``--floor`` asks how far implementation work can take the projection: it records every
matrix product (``mm``, ``addmm``, ``bmm``, convolutions) of one acting step and of one
mini-batch update (forward and backward) of each pipeline, replays each at its shape on this
CPU, and prints their time beside the measured one and the 2000-episode projection they
alone would give. That is a floor for any rewrite that keeps the networks, the batch and the
schedule: only fewer or smaller products (another schedule, another network) go below it.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictSequential
from torch.utils._python_dispatch import TorchDispatchMode
from torchrl.envs import Compose, TransformedEnv

from gamfq_trl.algorithms import build_agent
from gamfq_trl.envs import make_env
from gamfq_trl.training.config import TrainConfig
from gamfq_trl.training.opponent_pool import SwitchablePolicy
from gamfq_trl.training.sharing import acting_policy, share_network
from gamfq_trl.training.train import use_shared_network


def training_config(overrides: list[str]):
    """The config ``scripts/train.py`` would run with ``overrides`` (the training defaults)."""
    from hydra import compose, initialize_config_dir

    from gamfq_trl.training.config import register_configs

    register_configs()
    with initialize_config_dir(
        config_dir=str(Path(__file__).parents[1] / "conf"), version_base="1.3"
    ):
        return compose("config", overrides=overrides)


SCALE_POINTS = ((81, 45), (256, 80))
"""``--scale``: (agents per team, map side) of the larger battles."""


DEFAULT_ALGOS = ("gamfq", "mfq")
"""What is timed without ``--algos`` (the GAMFQ / MFQ comparison)."""


def algo_overrides(spec: str) -> list[str]:
    """Config overrides of an ``--algos`` entry: ``name`` or ``name:option=value,...``
    (``algo=name`` then ``algo.option=value`` for each)."""
    name, _, opts = spec.partition(":")
    return [f"algo={name}"] + [f"algo.{o}" for o in opts.split(",") if o]


def build(
    algo: str, task: str, env_overrides: dict | None = None, joint_acting: bool = False
) -> dict:
    """Env, agents and acting policy of ``algo`` (both groups; an :func:`algo_overrides`
    spec); ``env_overrides``: extra ``make_env`` options (team sizes, map size).

    As in training, the battle tasks share one network between the groups
    (``train.shared_network``); ``joint_acting=True`` acts for both in one pass
    (``train.joint_acting``, :class:`JointActing`) instead of one call per group."""
    torch.manual_seed(0)
    cfg = training_config([*algo_overrides(algo), f"env={task}"])
    opts = OmegaConf.to_container(cfg.algo, resolve=True)
    opts.pop("name")
    # the env training builds (its minimap channels, rewards, radius), with long episodes
    env_opts = OmegaConf.to_container(cfg.env, resolve=True)
    env_opts.pop("task")
    env_opts.update(seed=0, max_steps=10_000, **(env_overrides or {}))
    base = make_env(task, **env_opts)
    agents = {g: build_agent(cfg.algo.name, base, g, opts) for g in base.group_names}
    if use_shared_network(cfg):
        agents = share_network(agents, base)
    env = TransformedEnv(base, Compose(*[p.clone() for a in agents.values() for p in a.primers]))
    acting = {g: SwitchablePolicy(a.policy) for g, a in agents.items()}
    if joint_acting:
        policy = acting_policy(acting, agents)
    else:
        policy = TensorDictSequential(*acting.values())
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
    """Seconds for ``steps`` env steps of env + policies (each steps every world of the
    batch)."""
    with torch.no_grad():
        t0 = time.perf_counter()
        p["data"] = p["env"].rollout(steps, p["policy"], break_when_any_done=False)
        return time.perf_counter() - t0


def loss_sum(terms: dict) -> torch.Tensor:
    """What the training loop minimises: the sum of the ``loss*`` entries."""
    return sum(v for k, v in terms.items() if k.startswith("loss"))


def group_samples(p: dict, batch_size: int) -> list[tuple]:
    """``(agent, mini-batch)`` for every group: the first ``batch_size`` world steps of the
    acting rollout, only the keys the group's loss reads (what its replay buffer holds)."""
    flat = p["data"].reshape(-1)
    return [
        (agent, flat[:batch_size].select(*agent.loss.in_keys, strict=False))
        for agent in p["agents"].values()
    ]


def time_update(p: dict, batch_size: int, updates: int) -> float:
    """Seconds for one mini-batch update of every group (mean over ``updates``); a network
    shared by both groups is updated once per group, as training does (it draws twice the
    mini-batches per collected step, one per group's side)."""
    total = 0.0
    for agent, sample in group_samples(p, batch_size):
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


MATRIX_OPS = {
    torch.ops.aten.mm.default,
    torch.ops.aten.addmm.default,
    torch.ops.aten.bmm.default,
    torch.ops.aten.baddbmm.default,
    torch.ops.aten.convolution.default,
    torch.ops.aten.convolution_backward.default,
}
"""The ops :func:`record_matrix_ops` keeps: the dense products the networks are made of."""


class _MatrixOpRecorder(TorchDispatchMode):
    """Counts every :data:`MATRIX_OPS` call with its argument shapes (a dispatch mode sees
    the backward's products too: the autograd engine runs CPU work on the calling thread)."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: Counter = Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if func in MATRIX_OPS:
            self.calls[(func, _signature(args))] += 1
        return func(*args, **(kwargs or {}))


def _signature(args) -> tuple:
    """Hashable stand-in for ``args``: tensors as (shape, dtype), the rest as they are."""
    out = []
    for a in args:
        if isinstance(a, torch.Tensor):
            out.append(("T", tuple(a.shape), a.dtype))
        elif isinstance(a, (list, tuple)):
            out.append(tuple(a))
        else:
            out.append(a)
    return tuple(out)


def _materialise(sig: tuple) -> list:
    """Arguments of one recorded call: random tensors of the recorded shapes."""
    args = []
    for a in sig:
        if isinstance(a, tuple) and a[:1] == ("T",):
            args.append(torch.randn(a[1], dtype=a[2]))
        elif isinstance(a, tuple):
            args.append(list(a))
        else:
            args.append(a)
    return args


def record_matrix_ops(fn: Callable[[], object]) -> Counter:
    """The :data:`MATRIX_OPS` calls of ``fn()``: ``{(op, signature): count}``."""
    with _MatrixOpRecorder() as rec:
        fn()
    return rec.calls


def replay_seconds(calls: Counter, repeats: int = 5) -> float:
    """Seconds the recorded products take when run alone at their shapes (each call timed
    ``repeats`` times, best kept, times its count): what a rewrite that fused everything
    else away would still spend."""
    total = 0.0
    for (op, sig), count in calls.items():
        args = _materialise(sig)
        op(*args)  # warm-up
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            op(*args)
            best = min(best, time.perf_counter() - t0)
        total += best * count
    return total


def matrix_floor(p: dict, batch_size: int) -> dict[str, float]:
    """Replayed seconds of the matrix products of one acting step (env excluded) and of one
    mini-batch update of every group (forward + backward, as :func:`time_update`)."""
    td = p["data"][..., -1]["next"].exclude("reward", "done", "terminated", "truncated")

    def act() -> None:
        with torch.no_grad():
            p["policy"](td.clone())

    update_calls: Counter = Counter()
    for agent, sample in group_samples(p, batch_size):

        def update(agent=agent, sample=sample) -> None:
            loss_sum(agent.loss(sample)).backward()
            agent.optimizer.zero_grad()

        update_calls += record_matrix_ops(update)
    return {
        "acting_matrix_s": replay_seconds(record_matrix_ops(act)),
        "update_matrix_s": replay_seconds(update_calls),
    }


def measure(
    task: str,
    steps: int,
    updates: int,
    batch_size: int,
    repeats: int,
    env_overrides: dict | None = None,
    algos: tuple[str, ...] = DEFAULT_ALGOS,
    joint_acting: bool = False,
    floor: bool = False,
) -> dict[str, dict[str, float]]:
    """Acting and update timings of ``algos`` (default GAMFQ and MFQ; :func:`algo_overrides`
    specs), interleaved, best of ``repeats``: ``acting_steps_s`` (world steps/s),
    ``update_s`` (one mini-batch of every group) and ``agents`` (mean alive agents per world
    step, all groups). ``env_overrides["num_envs"]`` worlds are stepped together;
    ``acting_steps_s`` counts each world's step."""
    pipes = {a: build(a, task, env_overrides, joint_acting) for a in algos}
    acting = dict.fromkeys(algos, float("inf"))
    update = dict.fromkeys(algos, float("inf"))
    for _ in range(repeats):  # interleaved, best of N: the machine is noisy
        for a in algos:
            acting[a] = min(acting[a], time_acting(pipes[a], steps))
            update[a] = min(update[a], time_update(pipes[a], batch_size, updates))
    res = {}
    worlds = (env_overrides or {}).get("num_envs", 1)
    for a in algos:
        flat = pipes[a]["data"].reshape(-1)
        groups = pipes[a]["groups"]
        alive = float(sum(flat.get((g, "mask")).sum() for g in groups)) / flat.numel()
        res[a] = {
            "acting_steps_s": steps * worlds / acting[a],
            "update_s": update[a],
            "agents": alive,
        }
        if floor:
            res[a].update(matrix_floor(pipes[a], batch_size))
    return res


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
    parser.add_argument(
        "--scale",
        action="store_true",
        help="also time battle 81 v 81 (map 45) and 256 v 256 (map 80) (a few minutes)",
    )
    parser.add_argument(
        "--num-envs", type=int, default=1, help="worlds stepped together when acting (env.num_envs)"
    )
    parser.add_argument(
        "--algos",
        default=",".join(DEFAULT_ALGOS),
        help="pipelines timed side by side, comma-separated; name:option=value;option=value "
        "sets algo options (default gamfq,mfq: the GAMFQ / MFQ comparison)",
    )
    parser.add_argument(
        "--joint-acting",
        action="store_true",
        help="act for both groups of a shared network in one policy pass (train.joint_acting=true)",
    )
    parser.add_argument(
        "--floor",
        action="store_true",
        help="also replay the matrix products alone: the projection no rewrite of the same "
        "networks and schedule can beat",
    )
    args = parser.parse_args()
    if args.num_envs < 1:
        parser.error(f"--num-envs {args.num_envs} must be >= 1")
    algos = tuple(a.strip().replace(";", ",") for a in args.algos.split(",") if a.strip())
    if not algos or len(set(algos)) != len(algos):
        parser.error(f"--algos {args.algos!r} must name distinct pipelines")
    if args.scale and algos != DEFAULT_ALGOS:
        parser.error("--scale compares gamfq and mfq only; leave --algos out")
    if args.floor and algos != DEFAULT_ALGOS:
        parser.error(f"--floor compares gamfq and mfq only; leave --algos {args.algos} out")
    torch.set_num_threads(args.threads)
    envs = {"num_envs": args.num_envs} if args.num_envs > 1 else None
    joint = args.joint_acting
    base = measure(
        args.task,
        args.steps,
        args.updates,
        args.batch_size,
        args.repeats,
        envs,
        algos,
        joint,
        floor=args.floor,
    )
    res = {}
    for a, m in base.items():
        r = {"acting_steps_s": m["acting_steps_s"]}
        r["agent_samples_s"] = args.batch_size * m["agents"] / m["update_s"]
        for length in (500, 100):
            n_updates = updates_per_episode(args, length)
            r[f"episode_s_L{length}"] = length / r["acting_steps_s"] + n_updates * m["update_s"]
        res[a] = r
    print(
        f"task={args.task} batch_size={args.batch_size} replay_ratio={args.replay_ratio}"
        f" threads={args.threads} num_envs={args.num_envs}"
        f" acting={'joint' if joint else 'per-group'}"
    )
    rows = [
        ("acting world steps/s", "acting_steps_s"),
        ("train agent-samples/s", "agent_samples_s"),
        ("episode s (L=500)", "episode_s_L500"),
        ("episode s (L=100)", "episode_s_L100"),
    ]
    if algos != DEFAULT_ALGOS:
        print_columns(res, base, rows)
        return
    print(f"{'':24s}{'gamfq':>12s}{'mfq':>12s}{'gamfq/mfq':>12s}")
    for label, key in rows:
        g, m = res["gamfq"][key], res["mfq"][key]
        print(f"{label:24s}{g:12.1f}{m:12.1f}{g / m:12.2f}")
    for length in (500, 100):
        hours = 2000 * res["gamfq"][f"episode_s_L{length}"] / 3600
        print(f"2000-episode GAMFQ self-play, all episodes L={length}: {hours:.2f} h projected")
    if args.floor:
        print_floor(base, args)
    if args.scale and args.task == "battle":
        print_scale(base, args)


def updates_per_episode(args: argparse.Namespace, length: int) -> float:
    """Mini-batch updates of every group in an episode of ``length`` world steps."""
    return args.replay_ratio * length / args.batch_size


def print_floor(base: dict, args: argparse.Namespace) -> None:
    """The ``--floor`` table: measured acting / update times beside their matrix products
    alone, and the 2000-episode L = 500 projection of each."""
    print("\nmatrix products alone (replayed at their shapes) against the measured times")
    print(f"{'':32s}{'gamfq':>12s}{'mfq':>12s}")
    rows = {}
    n_updates = updates_per_episode(args, 500)
    for a in ("gamfq", "mfq"):
        m = base[a]
        rows[a] = {
            "act": 1e3 / m["acting_steps_s"],
            "act_mm": 1e3 * m["acting_matrix_s"] / max(1, args.num_envs),
            "upd": 1e3 * m["update_s"],
            "upd_mm": 1e3 * m["update_matrix_s"],
        }
        ep = 500 * rows[a]["act_mm"] / 1e3 + n_updates * m["update_matrix_s"]
        rows[a]["floor_h"] = 2000 * ep / 3600
        rows[a]["share"] = m["update_matrix_s"] / m["update_s"]
    for label, key, fmt in (
        ("acting ms per world step", "act", ".2f"),
        ("  of which matrix products", "act_mm", ".2f"),
        ("update ms (all groups)", "upd", ".1f"),
        ("  of which matrix products", "upd_mm", ".1f"),
        ("  matrix share of the update", "share", ".2f"),
        ("2000 episodes L=500, products h", "floor_h", ".2f"),
    ):
        g, m = rows["gamfq"][key], rows["mfq"][key]
        print(f"{label:32s}{g:12{fmt}}{m:12{fmt}}")


def print_columns(res: dict, base: dict, rows: list[tuple[str, str]]) -> None:
    """The ``--algos`` table: one column per pipeline, plus the update time per mini-batch."""
    widths = {a: max(12, len(a) + 2) for a in res}
    print(f"{'':24s}" + "".join(f"{a:>{widths[a]}s}" for a in res))
    for label, key in [*rows, ("update ms (all groups)", None)]:
        vals = [1e3 * base[a]["update_s"] if key is None else res[a][key] for a in res]
        print(f"{label:24s}" + "".join(f"{v:{widths[a]}.1f}" for a, v in zip(res, vals)))


def agent_step_costs(m: dict[str, float], batch_size: int, replay_ratio: float) -> dict:
    """Acting agent-steps/s, training agent-samples/s and the episode cost per agent-step
    (us; acting plus the default schedule's ``replay_ratio / batch_size`` updates per step)."""
    act = m["acting_steps_s"] * m["agents"]
    train = batch_size * m["agents"] / m["update_s"]
    per_step = 1.0 / m["acting_steps_s"] + replay_ratio / batch_size * m["update_s"]
    return {"act": act, "train": train, "us": 1e6 * per_step / m["agents"]}


def print_scale(base: dict, args: argparse.Namespace) -> None:
    """Time the :data:`SCALE_POINTS` and print agent-steps/s next to the 25 v 25 point."""
    points = {"25v25 map 28": base}
    for n, size in SCALE_POINTS:
        points[f"{n}v{n} map {size}"] = measure(
            "battle",
            max(20, args.steps // 4),
            max(2, args.updates // 5),
            args.batch_size,
            2,
            {
                "n_red": n,
                "n_blue": n,
                "map_size": size,
                **({"num_envs": args.num_envs} if args.num_envs > 1 else {}),
            },
            joint_acting=args.joint_acting,
        )
    print(
        "\nscale (battle; acting agent-steps/s, training agent-samples/s, episode us per agent-step)"
    )
    head = f"{'':16s}{'agents':>8s}"
    for a in ("gamfq", "mfq"):
        head += f"{a + ' act':>12s}{a + ' train':>12s}{a + ' us':>10s}"
    print(head + f"{'us vs 25v25 g/m':>18s}")
    ref = {a: agent_step_costs(base[a], args.batch_size, args.replay_ratio) for a in base}
    for label, res in points.items():
        costs = {a: agent_step_costs(res[a], args.batch_size, args.replay_ratio) for a in res}
        line = f"{label:16s}{res['gamfq']['agents']:8.0f}"
        for a in ("gamfq", "mfq"):
            c = costs[a]
            line += f"{c['act']:12.0f}{c['train']:12.0f}{c['us']:10.1f}"
        rel = "/".join(f"{costs[a]['us'] / ref[a]['us']:.2f}" for a in ("gamfq", "mfq"))
        print(line + f"{rel:>18s}")


if __name__ == "__main__":
    main()
