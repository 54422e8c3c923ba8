"""Predator-prey round-robin in the terms that separate runs there: how fast each run's
predators catch, and how long each run's prey hold out, against every other run.

    python scripts/pp_roles.py results/reproduction/predator_prey [--out DIR]

On predator-prey the face-off winner says little: prey cannot attack, so a predator team
that catches one prey wins the round and every side-swapped win rate sits near 0.5 (README
"Evaluation"). The round records say more. For every run this reads the face-offs of the
round-robin (``faceoffs/*.json``, written by ``scripts/reproduce.py evaluate``) and pools:

* as predator: the mean round length (steps until the last prey is caught, or the episode
  limit) and the fraction of prey caught;
* as prey: the mean round length (steps the run's prey hold out) and the fraction of its prey
  alive at the end.

Per variant (the run folder above ``s<seed>``) it gives the mean over seeds of the per-run
means and a 95% interval over seeds (t interval on the seed means, clipped to the value's
range; none with one seed).
A matrix per variant pair (rows: the predators' variant, columns: the prey's; rounds pooled
over every pair of their seeds, the diagonal from rounds between different seeds of one
variant) gives the mean round length and the prey fraction left, so that one opponent that
never catches (MFAC's predators) does not hide the others behind its pooled mean.
Writes ``pp_roles.md`` and ``pp_roles.json`` into ``--out`` (default: the task folder).
``scripts/reproduce.py evaluate`` writes the same for predator-prey by itself; the tables come
from :mod:`gamfq_trl.evaluation.roles`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gamfq_trl.evaluation.roles import role_table, roles_markdown  # noqa: E402


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("task_dir", help="results/reproduction/predator_prey (holds faceoffs/)")
    p.add_argument("--out", default=None, help="where pp_roles.md/json go (default: task_dir)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    task_dir = Path(args.task_dir)
    files = sorted((task_dir / "faceoffs").glob("faceoff_*.json"))
    if not files:
        print(f"error: no faceoffs/faceoff_*.json under {task_dir}", file=sys.stderr)
        return 2
    faceoffs = [json.loads(f.read_text()) for f in files]
    tasks = {f.get("task") for f in faceoffs}
    if tasks != {"predator_prey"}:
        print(
            f"error: {task_dir} holds face-offs of {sorted(map(str, tasks))}, not predator_prey",
            file=sys.stderr,
        )
        return 2
    table = role_table(faceoffs)
    out = Path(args.out) if args.out else task_dir
    out.mkdir(parents=True, exist_ok=True)
    (out / "pp_roles.json").write_text(json.dumps(table, indent=1) + "\n")
    (out / "pp_roles.md").write_text(roles_markdown(table))
    print(roles_markdown(table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
