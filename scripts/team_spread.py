"""How spread out each team plays: mean distance of its living agents to their centroid.

    python scripts/team_spread.py RUN scripted [--steps 0,10,25,40,60] [--worlds 8]
    python scripts/team_spread.py RUN RUN             # a run in self-play

RUN1 plays group A (red / predator), RUN2 group B; either may be a run directory or
``random`` / ``chaser`` / ``scripted`` (``--task`` when both are fixed). Greedy play from
the same starts on ``--worlds`` worlds; prints each team's spread (cells) and living agents
at each step and, with ``--out``, writes them as JSON. On Battle-Gathering the trained teams
scatter over the food while ``scripted`` stays one block (docs/learning.md). Bad input: a
one-line error and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run1", help="run directory, 'random', 'chaser' or 'scripted' (group A)")
    p.add_argument("run2", help="run directory, 'random', 'chaser' or 'scripted' (group B)")
    p.add_argument("--which", default="final", help="final | best | last | averaged | epNNNNN")
    p.add_argument("--task", default=None, help="task, needed only when both are fixed")
    p.add_argument("--steps", default="0,10,25,40,60", help="comma-separated steps to report")
    p.add_argument("--worlds", type=int, default=8, help="worlds played at once (default 8)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="write the trace to this JSON file")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Play the steps and print the spread table; return the exit code."""
    args = parse_args(argv)
    torch.set_num_threads(1)
    from gamfq_trl.evaluation.formation import spread_trace
    from gamfq_trl.evaluation.runs import RunError, load_run

    try:
        steps = [int(s) for s in args.steps.split(",") if s.strip()]
        side_a, side_b = load_run(args.run1, args.which), load_run(args.run2, args.which)
        trace = spread_trace(
            side_a, side_b, task=args.task, steps=steps, worlds=args.worlds, seed=args.seed
        )
    except (ValueError, RunError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    groups = [k for k in trace if isinstance(trace[k], dict)]
    labels = {groups[0]: side_a.label, groups[1]: side_b.label}
    print(f"{trace['task']}, {trace['worlds']} worlds, greedy; spread = mean distance to centroid")
    print("step  " + "  ".join(f"{labels[g][:24]:>24s} ({g}) spread / alive" for g in groups))
    for i, t in enumerate(trace["steps"]):
        cells = [f"{trace[g]['spread'][i]:>30.2f} / {trace[g]['alive'][i]:5.1f}" for g in groups]
        print(f"{t:4d}  " + "  ".join(cells))
    if args.out:
        trace["labels"] = labels
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(trace, indent=1))
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
