"""One Markdown report over a folder of training runs, with PNG figures beside it.

    python scripts/report.py runs/ [--out results/report.md] [--faceoff-rounds 50]

Finds every run directory (``checkpoints/*.pt``) under the folder and writes: a table of
runs (algo, task, seed, R, episodes, final mean reward over the last 10% of episodes),
training curves with least-squares fits per algorithm, face-off bars from face-off JSONs in
the folder (``--faceoff-rounds N`` first plays N rounds of each run against
``--opponent``), a radius ablation figure when runs differ in ``env.radius``, and the
round-robin tables found in the folder. Bad input fails with a one-line error (exit 2).
"""

from __future__ import annotations

import argparse
import sys

import torch


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("folder", help="folder searched recursively for run directories")
    p.add_argument("--out", default=None, help="Markdown path (default <folder>/report.md)")
    p.add_argument("--faceoff-rounds", type=int, default=0, help="quick face-off rounds per run")
    p.add_argument("--opponent", default="scripted", choices=["scripted", "chaser", "random"])
    p.add_argument(
        "--which", default="final", help="final | best | last | averaged | epNNNNN (a snapshot)"
    )
    p.add_argument("--num-envs", type=int, default=8)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Build the report; return the exit code."""
    args = parse_args(argv)
    torch.set_num_threads(1)
    from gamfq_trl.evaluation.report import build_report

    try:
        path = build_report(
            args.folder,
            args.out,
            faceoff_rounds=args.faceoff_rounds,
            opponent=args.opponent,
            which=args.which,
            num_envs=args.num_envs,
        )
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
