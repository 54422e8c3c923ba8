"""Average the networks of a run's last policy snapshots into ``checkpoints/averaged.pt``.

    python scripts/average_snapshots.py RUN --last 4
    python scripts/faceoff.py RUN scripted --which averaged

The snapshots (``train.snapshot_every``) are averaged entry by entry, online and target
weights alike (stochastic weight averaging over snapshots); the result is played like any
checkpoint, with the run's ``train.eval_weights`` unless ``--weights`` says otherwise.
``train.average_last=N`` writes the same file at the end of training. Bad input fails with a
one-line error and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", help="training run directory (with checkpoints/epNNNNN.pt)")
    p.add_argument("--last", type=int, default=4, help="how many of the last snapshots")
    p.add_argument("--name", default="averaged.pt", help="output file in checkpoints/")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Write the averaged checkpoint; return the exit code."""
    args = parse_args(argv)
    from gamfq_trl.training.weights import average_snapshots

    ckpt_dir = Path(args.run) / "checkpoints"
    try:
        if not ckpt_dir.is_dir():
            raise ValueError(f"{args.run}: no checkpoints/ folder (expected a training run dir)")
        path = average_snapshots(ckpt_dir, args.last, args.name)
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
