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
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gamfq_trl.evaluation.stats import seed_interval  # noqa: E402


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("task_dir", help="results/reproduction/predator_prey (holds faceoffs/)")
    p.add_argument("--out", default=None, help="where pp_roles.md/json go (default: task_dir)")
    return p.parse_args(argv)


def role_records(faceoff: dict[str, Any]) -> list[tuple[str, str, dict[str, float]]]:
    """``(run, role, stats)`` per round of one face-off JSON: each round gives one predator
    and one prey entry. ``stats``: ``length`` and ``prey_fraction`` (prey alive at the end /
    prey at the start)."""
    out = []
    n_prey = faceoff["env_options"]["n_prey"]
    for rec in faceoff["records"]:
        side1_pred = rec["side1_group"] == "predator"
        pred, prey = (
            (faceoff["side1"], faceoff["side2"])
            if side1_pred
            else (faceoff["side2"], faceoff["side1"])
        )
        prey_alive = rec["side2_survivors"] if side1_pred else rec["side1_survivors"]
        stats = {"length": float(rec["length"]), "prey_fraction": prey_alive / n_prey}
        out.append((pred, "predator", stats))
        out.append((prey, "prey", stats))
    return out


def _mean_interval(values: list[float], upper: float = math.inf) -> dict[str, float | None]:
    """Mean and 95% t interval over seeds, clipped to the value's range ``[0, upper]``."""
    return seed_interval(values, low=0.0, high=upper)


def role_table(faceoffs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-run and per-variant means of the round length and prey fraction in each role."""
    pooled: dict[tuple[str, str], list[dict[str, float]]] = defaultdict(list)
    for f in faceoffs:
        for run, role, stats in role_records(f):
            pooled[run, role].append(stats)
    runs = {}
    for (run, role), rows in sorted(pooled.items()):
        runs.setdefault(run, {})[role] = {
            "rounds": len(rows),
            "length": statistics.fmean(r["length"] for r in rows),
            "prey_fraction": statistics.fmean(r["prey_fraction"] for r in rows),
        }
    variants: dict[str, dict[str, dict[str, Any]]] = {}
    by_variant: dict[str, list[str]] = defaultdict(list)
    for run in runs:
        by_variant[run.split("/")[0]].append(run)
    for variant, names in sorted(by_variant.items()):
        variants[variant] = {}
        for role in ("predator", "prey"):
            have = [runs[n][role] for n in names if role in runs[n]]
            if have:
                variants[variant][role] = {
                    "length": _mean_interval([h["length"] for h in have]),
                    "prey_fraction": _mean_interval([h["prey_fraction"] for h in have], 1.0),
                }
    return {"runs": runs, "variants": variants, "matrix": role_matrix(faceoffs)}


def role_matrix(faceoffs: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, float]]]:
    """``matrix[predator_variant][prey_variant]``: ``rounds``, mean ``length`` and mean
    ``prey_fraction`` left, over every round in which runs of those variants met in those
    roles (all their seed pairs pooled)."""
    cells: dict[tuple[str, str], list[dict[str, float]]] = defaultdict(list)
    for f in faceoffs:
        recs = role_records(f)
        for (pred, _, stats), (prey, _, _) in zip(recs[::2], recs[1::2]):
            cells[pred.split("/")[0], prey.split("/")[0]].append(stats)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for (pred, prey), rows in sorted(cells.items()):
        out.setdefault(pred, {})[prey] = {
            "rounds": len(rows),
            "length": statistics.fmean(r["length"] for r in rows),
            "prey_fraction": statistics.fmean(r["prey_fraction"] for r in rows),
        }
    return out


def _fmt(cell: dict[str, Any], digits: int) -> str:
    if cell["low"] is None:
        return f"{cell['mean']:.{digits}f}"
    return f"{cell['mean']:.{digits}f} ({cell['low']:.{digits}f}-{cell['high']:.{digits}f})"


def to_markdown(table: dict[str, Any]) -> str:
    """The per-variant table (95% over seeds) and the per-run table."""
    lines = [
        "## Predator-prey round-robin by role",
        "",
        "Pooled over every round-robin opponent; per variant the mean of the seed means with a "
        "95% t interval over seeds. As predator lower length (faster catch) and lower prey "
        "fraction are better; as prey, higher.",
        "",
        "| variant | seeds | as predator: round length | prey left | as prey: round length | prey left |",
        "|---|---:|---|---|---|---|",
    ]
    for variant, roles in table["variants"].items():
        pred, prey = roles.get("predator"), roles.get("prey")
        seeds = (pred or prey)["length"]["seeds"]
        cells = []
        for role in (pred, prey):
            cells += (
                ["—", "—"]
                if role is None
                else [
                    _fmt(role["length"], 1),
                    _fmt(role["prey_fraction"], 3),
                ]
            )
        lines.append(f"| {variant} | {seeds} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "| run | rounds as predator | length | prey left | rounds as prey | length | prey left |",
    ]
    lines.append("|---|---:|---:|---:|---:|---:|---:|")
    for run, roles in table["runs"].items():
        cells = []
        for role in ("predator", "prey"):
            r = roles.get(role)
            cells += (
                ["0", "—", "—"]
                if r is None
                else [
                    str(r["rounds"]),
                    f"{r['length']:.1f}",
                    f"{r['prey_fraction']:.3f}",
                ]
            )
        lines.append(f"| `{run}` | " + " | ".join(cells) + " |")
    matrix = table.get("matrix") or {}
    preys = sorted({prey for row in matrix.values() for prey in row})
    if matrix:
        lines += [
            "",
            "### By opponent: rows are the predators' variant, columns the prey's",
            "",
            "Mean round length (steps until the last prey is caught, or the episode limit) / "
            "prey fraction left at the end, rounds pooled over every pair of seeds.",
            "",
            "| predators \\ prey | " + " | ".join(preys) + " |",
            "|---|" + "---|" * len(preys),
        ]
        for pred, row in matrix.items():
            cells = [
                f"{row[q]['length']:.1f} / {row[q]['prey_fraction']:.3f}" if q in row else "—"
                for q in preys
            ]
            lines.append(f"| {pred} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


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
    (out / "pp_roles.md").write_text(to_markdown(table))
    print(to_markdown(table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
