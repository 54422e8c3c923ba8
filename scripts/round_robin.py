"""Round-robin over many runs on one task: every pair plays a face-off.

    python scripts/round_robin.py RUN [RUN ...] --rounds 100 --out results/rr
    python scripts/round_robin.py --runs-dir runs/battle --rounds 100 --out results/rr

Entries can be run directories, ``random``, ``chaser`` or ``scripted``; ``--runs-dir`` adds
every run found under a folder. Writes ``round_robin.md`` (the paper's ELO table in the
layout of its Tables 2-4, Bradley-Terry Elo per algorithm and per run with bootstrap
intervals, and the wins matrix), ``round_robin.json`` and one
``faceoffs/faceoff_<label1>__<label2>.json`` per pair (reused when present, so an interrupted
tournament resumes). Bad input fails with a
one-line error and exit code 2 before any round is played.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("entries", nargs="*", help="run directories, 'random', 'chaser' or 'scripted'")
    p.add_argument("--runs-dir", default=None, help="also add every run under this folder")
    p.add_argument("--rounds", type=int, default=1000, help="rounds per pair (default 1000)")
    p.add_argument(
        "--which",
        default="final",
        help="final | best | last | averaged | policy (published networks) | epNNNNN (a snapshot)",
    )
    p.add_argument("--out", default="results/round_robin", help="output folder")
    p.add_argument("--task", default=None, help="task, needed only when all are fixed")
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-steps", type=int, default=None, help="override the episode length")
    p.add_argument("--pp-rule", default="fraction", choices=["fraction", "survivors"])
    p.add_argument("--n-boot", type=int, default=200, help="bootstrap replicates")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--weights",
        choices=("online", "target"),
        default=None,
        help="network weights trained runs play with (default: each run's train.eval_weights)",
    )
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Run the tournament; return the exit code."""
    args = parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    from gamfq_trl.evaluation.runs import check_same_task, find_run_dirs, load_run
    from gamfq_trl.evaluation.tournament import round_robin

    try:
        entries: list[str | Path] = list(args.entries)
        if args.runs_dir:
            if not Path(args.runs_dir).is_dir():
                raise ValueError(f"{args.runs_dir}: --runs-dir is not a directory")
            found = find_run_dirs(args.runs_dir)
            if not found:
                raise ValueError(f"{args.runs_dir}: no run directories (checkpoints/*.pt) found")
            entries += found
        if len(entries) < 2:
            raise ValueError(f"need at least 2 entries, got {len(entries)}")
        if args.rounds < 1:
            raise ValueError(f"--rounds {args.rounds} must be >= 1")
        sides = [load_run(e, args.which, args.weights) for e in entries]
        check_same_task(*sides, task=args.task)
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out = Path(args.out)
    result = round_robin(
        sides,
        rounds=args.rounds,
        num_envs=args.num_envs,
        seed=args.seed,
        which=args.which,
        task=args.task,
        task_options={"max_steps": args.max_steps} if args.max_steps else None,
        rule=args.pp_rule,
        n_boot=args.n_boot,
        progress=not args.no_progress,
        save_dir=out / "faceoffs",
    )
    md, js = result.write(out, match_dir=out / "faceoffs")
    print(result.to_markdown())
    print(f"wrote {md} and {js}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
