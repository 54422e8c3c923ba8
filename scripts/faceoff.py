"""Face-off between two runs or fixed opponents (random, chaser, scripted), sides swapped halfway.

    python scripts/faceoff.py RUN1 RUN2 --rounds 100 --which final --out results/

Prints a summary table and writes ``<out>/faceoff_<name1>_vs_<name2>.json`` and ``.csv``
(per-round records; ``faceoff_<name1>_<which>_vs_...`` for a ``--which`` other than
``final``). Bad input fails with a one-line error and exit code 2 before any round is played.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Any

import torch
import yaml


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run1", help="run directory, 'random', 'chaser' or 'scripted'")
    p.add_argument("run2", help="run directory, 'random', 'chaser' or 'scripted'")
    p.add_argument("--rounds", type=int, default=1000, help="rounds in all (default 1000)")
    p.add_argument(
        "--which",
        default="final",
        help="final | best | last | averaged | policy (published networks) | epNNNNN (a snapshot) | lineageK (train.population)",
    )
    p.add_argument("--out", default="results", help="output folder (default results/)")
    p.add_argument("--task", default=None, help="task, needed only when both are fixed")
    p.add_argument("--num-envs", type=int, default=8, help="worlds stepped together")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-steps", type=int, default=None, help="override the episode length")
    p.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override an env option for the face-off (repeatable), e.g. score a run trained "
        "with env.food_kill_reward=5 on the paper's rewards: --env food_kill_reward=80. "
        "Reward options also change an input: agents observe their last reward over the "
        "task's largest reward",
    )
    p.add_argument(
        "--pp-rule",
        default="fraction",
        choices=["fraction", "survivors"],
        help="predator-prey winner rule (default fraction; see README 'Evaluation')",
    )
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--weights",
        choices=("online", "target"),
        default=None,
        help="network weights trained runs play with (default: each run's train.eval_weights)",
    )
    return p.parse_args(argv)


def env_overrides(pairs: list[str]) -> dict[str, Any]:
    """``["food_kill_reward=80", ...]`` as env options (values parsed as YAML scalars).

    Raises ``ValueError`` naming a pair without ``=``."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--env {pair!r} is not KEY=VALUE (e.g. --env food_kill_reward=80)")
        out[key] = yaml.safe_load(value)
    return out


def reward_note(options: dict[str, Any]) -> str | None:
    """A one-line note when ``options`` change rewards, which trained agents also observe
    (their last reward over the task's largest one is an input feature), else ``None``."""
    keys = sorted(k for k in options if k.endswith(("_reward", "_penalty")))
    if not keys:
        return None
    return (
        f"note: --env {', '.join(keys)} also change(s) what trained agents observe (their "
        "last reward, scaled by the task's largest reward), not only the scores"
    )


def slug(label: str) -> str:
    """A file-name friendly version of a side label."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", label).strip("-") or "side"


def main(argv: list[str] | None = None) -> int:
    """Run the face-off; return the exit code."""
    args = parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    from gamfq_trl.evaluation.faceoff import faceoff
    from gamfq_trl.evaluation.runs import check_same_task, load_run

    try:
        if args.rounds < 1 or args.num_envs < 1:
            raise ValueError(f"--rounds {args.rounds} and --num-envs {args.num_envs} must be >= 1")
        s1 = load_run(args.run1, args.which, args.weights)
        s2 = load_run(args.run2, args.which, args.weights)
        task = check_same_task(s1, s2, task=args.task)
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    opts = {"max_steps": args.max_steps} if args.max_steps else {}
    try:
        opts.update(env_overrides(args.env))
        if opts:
            from gamfq_trl.envs import make_task

            make_task(task, **opts)  # unknown keys, bad values: before any round is played
    except (ValueError, TypeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    note = reward_note(opts)
    if note:
        print(note, file=sys.stderr)
    result = faceoff(
        s1,
        s2,
        task_options=opts,
        rounds=args.rounds,
        num_envs=args.num_envs,
        seed=args.seed,
        which=args.which,
        progress=not args.no_progress,
        task=args.task,
        rule=args.pp_rule,
    )
    print(result.format_summary())
    out = Path(args.out)
    # a snapshot's (or best/last/...) figures get their own files; the final's keep the plain name
    tag = "" if args.which == "final" else f"_{slug(args.which)}"
    stem = f"faceoff_{slug(s1.label)}{tag}_vs_{slug(s2.label)}"
    js = result.to_json(out / f"{stem}.json")
    cs = result.to_csv(out / f"{stem}.csv")
    print(f"wrote {js} and {cs}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
