"""Compose one team from the groups of several runs (e.g. predators of one, prey of another).

    python scripts/compose_team.py runs/pp/team_s0 predator=runs/pp/predresp_s0 prey=runs/pp/preyresp_s0
    python scripts/pp_compare.py runs/pp/team_s0 --opponent scripted

Writes ``OUT/checkpoints/final.pt`` holding each group's networks from the run named for it
(``--which``: that checkpoint of every source, default ``final``; a source may also be a
``.pt`` file), played by face-offs, ``pp_compare.py`` and round-robins as any run
(``gamfq_trl.evaluation.compose``). The sources must share task, algorithm, network
configuration and ``train.eval_weights``. Bad input fails with a one-line error and exit code
2 before anything is written; an existing OUT is not overwritten.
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
    p.add_argument("out", help="run directory to write (must not hold checkpoints yet)")
    p.add_argument("groups", nargs="+", help="GROUP=RUN for every group of the task")
    p.add_argument("--which", default="final", help="checkpoint of every source (final, ...)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Write the composed checkpoint; return the exit code."""
    args = parse_args(argv)
    from gamfq_trl.evaluation.compose import compose_team, parse_group_sources
    from gamfq_trl.evaluation.runs import RunError

    out = Path(args.out)
    try:
        if (out / "checkpoints").exists():
            raise RunError(f"{out}/checkpoints exists: choose a new output directory")
        path = compose_team(parse_group_sources(args.groups), out, args.which)
    except RunError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
