"""Predator-prey face-offs by role: how fast a run's predators catch, how long its prey last.

On predator-prey the face-off winner says little: prey cannot attack, so under the
``fraction`` rule a predator team that catches one prey wins its round and every
side-swapped win rate sits at 0.5 (README "Evaluation"). The round records say more: each
round has one predator and one prey side, its ``length`` (steps until the last prey is
caught, or the episode limit) and the prey alive at the end.

* :func:`role_table` pools every run's rounds in each role over a list of face-offs (a
  round-robin) and gives per variant (the run label before ``/s<seed>``) the mean over seeds
  with a 95% t interval over seeds;
* :func:`role_matrix` keeps every (predator variant, prey variant) pair apart, so that one
  opponent that never catches does not hide the others behind a pooled mean;
* :func:`fixed_role_rows` scores runs against fixed opponents (``scripted``: our predators
  against its prey, our prey against its predators), per variant and opponent, with a 95%
  interval over rounds and one over seeds.

Face-offs are :class:`~gamfq_trl.evaluation.faceoff.FaceoffResult` objects or their JSON
dicts (``FaceoffResult.to_json``). ``scripts/pp_roles.py`` and ``scripts/reproduce.py
evaluate`` write these tables.

>>> rec = {"side1_group": "predator", "length": 12, "side1_survivors": 40, "side2_survivors": 0}
>>> f = {"side1": "a/s0", "side2": "scripted", "env_options": {"n_prey": 20}, "records": [rec]}
>>> [(run, role, s["length"]) for run, role, s in role_records(f)]
[('a/s0', 'predator', 12.0), ('scripted', 'prey', 12.0)]
"""

from __future__ import annotations

import dataclasses
import math
import statistics
from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

from .stats import seed_interval

__all__ = [
    "fixed_role_rows",
    "fixed_roles_markdown",
    "role_matrix",
    "role_records",
    "role_table",
    "roles_markdown",
]

Faceoff = Any  # a FaceoffResult or its JSON dict (Mapping[str, Any])


def _as_dict(faceoff: Faceoff) -> Mapping[str, Any]:
    """The fields :func:`role_records` reads, from a dict or a FaceoffResult."""
    if isinstance(faceoff, Mapping):
        return faceoff
    if dataclasses.is_dataclass(faceoff):
        return {k: getattr(faceoff, k) for k in ("side1", "side2", "env_options", "records")}
    raise TypeError(f"expected a face-off dict or FaceoffResult, got {type(faceoff).__name__}")


def role_records(faceoff: Faceoff) -> list[tuple[str, str, dict[str, float]]]:
    """``(run, role, stats)`` per round of one face-off JSON: each round gives one predator
    and one prey entry. ``stats``: ``length`` and ``prey_fraction`` (prey alive at the end /
    prey at the start)."""
    faceoff = _as_dict(faceoff)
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


def role_table(faceoffs: Sequence[Faceoff]) -> dict[str, Any]:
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


def role_matrix(faceoffs: Sequence[Faceoff]) -> dict[str, dict[str, dict[str, float]]]:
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


def _fmt_interval(cell: dict[str, Any], digits: int) -> str:
    if cell["low"] is None:
        return f"{cell['mean']:.{digits}f}"
    return f"{cell['mean']:.{digits}f} ({cell['low']:.{digits}f}-{cell['high']:.{digits}f})"


def roles_markdown(table: dict[str, Any]) -> str:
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
                    _fmt_interval(role["length"], 1),
                    _fmt_interval(role["prey_fraction"], 3),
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


def _round_interval(values: Sequence[float], upper: float = math.inf) -> dict[str, float]:
    """Mean over rounds and its 95% normal interval, clipped to ``[0, upper]``."""
    mean = statistics.fmean(values)
    half = 1.96 * statistics.stdev(values) / math.sqrt(len(values)) if len(values) > 1 else 0.0
    return {"mean": mean, "low": max(0.0, mean - half), "high": min(upper, mean + half)}


def fixed_role_rows(fixed: Mapping[str, Sequence[Faceoff]]) -> list[dict[str, Any]]:
    """Runs against fixed opponents, by role: one row per (variant, opponent, role).

    ``fixed`` maps an opponent name (``scripted``) to the face-offs of runs (side 1, labelled
    ``<variant>/s<seed>``) against it. A row: ``variant``, ``opponent``, ``role`` (the run's),
    ``seeds``, ``rounds``; ``length`` (mean steps until the last prey was caught, or the
    episode limit ``env_options["max_steps"]``, which also bounds the intervals: lower is
    better for our predators, higher for our prey) and ``prey_fraction``
    (prey alive at the end), each as ``{mean, low, high}`` with a 95% interval over the
    pooled rounds; ``length_seeds`` / ``prey_fraction_seeds`` the same over training seeds
    (:func:`~gamfq_trl.evaluation.stats.seed_interval`); ``per_seed`` the seed means of the
    length.
    """
    rows = []
    for opponent, faceoffs in fixed.items():
        per: dict[tuple[str, str], dict[str, list[dict[str, float]]]] = defaultdict(
            lambda: defaultdict(list)
        )
        limit = math.inf  # the episode limit bounds the steps (and their intervals)
        for f in faceoffs:
            d = _as_dict(f)
            limit = min(limit, float(d["env_options"].get("max_steps", math.inf)))
            for run, role, stats in role_records(d):
                if run == d["side1"]:
                    per[run.split("/s")[0], role][run].append(stats)
        for (variant, role), runs in sorted(per.items()):
            every = [s for stats in runs.values() for s in stats]
            seed_len = [statistics.fmean(s["length"] for s in ss) for ss in runs.values()]
            seed_frac = [statistics.fmean(s["prey_fraction"] for s in ss) for ss in runs.values()]
            rows.append(
                {
                    "variant": variant,
                    "opponent": opponent,
                    "role": role,
                    "seeds": len(runs),
                    "rounds": len(every),
                    "length": _round_interval([s["length"] for s in every], limit),
                    "prey_fraction": _round_interval([s["prey_fraction"] for s in every], 1.0),
                    "length_seeds": seed_interval(seed_len, low=0.0, high=limit),
                    "prey_fraction_seeds": seed_interval(seed_frac, low=0.0, high=1.0),
                    "per_seed": seed_len,
                }
            )
    return rows


def fixed_roles_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """:func:`fixed_role_rows` as a Markdown table (one line per variant, opponent, role)."""

    def cell(x: Mapping[str, Any], digits: int) -> str:
        if x.get("low") is None:
            return f"{x['mean']:.{digits}f}"
        return f"{x['mean']:.{digits}f} ({x['low']:.{digits}f}-{x['high']:.{digits}f})"

    lines = [
        "| variant | opponent | our role | seeds | rounds | steps, pooled (95% over rounds)"
        " | steps, mean over seeds (95% over seeds) | prey left, pooled | per seed (steps) |",
        "|---|---|---|---:|---:|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['opponent']} | {r['role']} | {r['seeds']} | {r['rounds']} "
            f"| {cell(r['length'], 1)} | {cell(r['length_seeds'], 1)} "
            f"| {cell(r['prey_fraction'], 3)} | {' / '.join(f'{x:.1f}' for x in r['per_seed'])} |"
        )
    return "\n".join(lines) + "\n"
