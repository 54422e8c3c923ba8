"""The reproduction study's figures for docs/reproduction.md, from its result files alone (no
training, no rounds played, no checkpoints read).

    python scripts/make_figures.py [--results results/reproduction] [--out docs/figures]

For every task folder under ``--results`` (``battle``, ``battle_gathering``,
``predator_prey``, ...; the layout of ``scripts/reproduce.py evaluate``) writes what its
files allow, and says on stderr what it skips:

* ``<task>_faceoff_bars.png``: win rate of each variant against each fixed opponent,
  pooled over seeds, with Wilson 95% error bars and the per-seed rates as dots
  (``summary.json``; the paper's Fig. 4);
* ``<task>_elo_over_seeds.png``: Bradley-Terry Elo per variant with its 95% interval from
  the bootstrap over training seeds and, thinner, the one over rounds only; the per-run
  Elo as dots (``round_robin.json``);
* ``<task>_training_curves.png``: per variant, the mean over seeds of the team reward per
  episode (battle tasks: mean of the two teams, as ``report.py``; other tasks: one panel
  per group), smoothed with a moving average, with its least-squares line
  (``runs/<variant>/s<seed>/episodes.jsonl[.gz]``; the paper's Fig. 3);
* ``<task>_gate_keep.png``: the GAMFQ gate's keep fraction over training (mean over seeds,
  one faint line per seed), by neighbour distance and by contact with an enemy
  (``gate/<variant>_s<seed>_gate_report.json``; a report without the training curve takes
  it from the run's episode log).

Prints one line per file written. A missing or empty results folder fails with a one-line
error and exit code 2.
"""

from __future__ import annotations

import argparse
import io
import json
import re
import sys
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import matplotlib  # noqa: E402

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from gate_report import keep_fraction_curve  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
from PIL import Image  # noqa: E402

from gamfq_trl.evaluation.report import BATTLE  # noqa: E402
from gamfq_trl.evaluation.stats import wilson_interval  # noqa: E402
from gamfq_trl.evaluation.tournament import PAPER_ORDER, display  # noqa: E402
from gamfq_trl.training.episode_stats import find_episode_log, read_episode_log  # noqa: E402

DPI = 110
TASK_FILES = ("summary.json", "round_robin.json", "runs", "gate")
"""What makes a folder under ``--results`` a task folder (any one of them)."""
GATE_REPORT = re.compile(r"^(?P<variant>.+)_s(?P<seed>\d+)_gate_report\.json$")
DEFAULT_BIN = 50  # episodes per keep-fraction bin when no gate report says otherwise


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--results", default="results/reproduction", help="the study's folder")
    p.add_argument("--out", default="docs/figures", help="folder for the PNG files")
    return p.parse_args(argv)


# --------------------------------------------------------------------------- inputs


def find_tasks(results: Path) -> list[Path]:
    """Task folders under ``results``: sub-folders holding any of :data:`TASK_FILES`."""
    if not results.is_dir():
        return []
    return sorted(
        d for d in results.iterdir() if d.is_dir() and any((d / f).exists() for f in TASK_FILES)
    )


def _read_json(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.is_file() else None


def variant_order(variant: str) -> tuple[int, int, str]:
    """Sort key of a variant: the paper's row order of its base algorithm
    (``gamfq_paper_gate`` sorts with ``gamfq``, after it), then the name."""
    for i, algo in enumerate(PAPER_ORDER):
        if variant == algo or variant.startswith(f"{algo}_"):
            return i, int(variant != algo), variant
    return len(PAPER_ORDER), 0, variant


def variant_colors(variants: Iterable[str]) -> dict[str, Any]:
    """One ``tab10`` colour per variant, in :func:`variant_order`."""
    cmap = plt.get_cmap("tab10")
    return {v: cmap(i % 10) for i, v in enumerate(sorted(set(variants), key=variant_order))}


def task_variants(task_dir: Path) -> set[str]:
    """Every variant a task folder's files name (so that a variant keeps its colour in
    every figure of the task, whichever of them it appears in)."""
    summary = _read_json(task_dir / "summary.json") or {}
    rr = _read_json(task_dir / "round_robin.json") or {}
    names = {r["variant"] for r in summary.get("fixed") or []}
    names |= set((rr.get("algos") or {}).values())
    names |= set(find_logs(task_dir))
    names |= {
        m["variant"] for p in (task_dir / "gate").glob("*") if (m := GATE_REPORT.match(p.name))
    }
    return names


def read_log(path: Path) -> list[dict[str, Any]]:
    """The training-episode records of an episode log, plain or ``.gz`` (later lines win for
    a repeated episode; lines without ``length`` are skipped)."""
    return [r for r in read_episode_log(path) if "length" in r]


def find_logs(task_dir: Path) -> dict[str, dict[int, Path]]:
    """``variant -> seed -> episode log`` (``episodes.jsonl``, else ``episodes.jsonl.gz``)
    of the runs under ``task_dir/runs``."""
    logs: dict[str, dict[int, Path]] = defaultdict(dict)
    for d in sorted((task_dir / "runs").glob("*/s*")):
        seed = d.name[1:]
        if seed.isdigit() and d.is_dir() and (p := find_episode_log(d)) is not None:
            logs[d.parent.name][int(seed)] = p
    return dict(logs)


def _save(fig: Any, path: Path) -> Path:
    """Write ``fig`` as a 256-colour PNG (a third of the RGBA file's size, and the figures
    are committed) and close it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    plt.close(fig)
    buf.seek(0)
    Image.open(buf).convert("RGB").quantize(colors=256).save(path, optimize=True)
    return path


# --------------------------------------------------------------------------- figures


def faceoff_bars(
    task_dir: Path, path: Path, task: str, colors: Mapping[str, Any] | None = None
) -> Path | None:
    """Grouped bars: pooled win rate of each variant against each fixed opponent with its
    Wilson 95% interval, per-seed win rates as dots (``summary.json``'s ``fixed`` rows).
    ``None`` when there are no such rows."""
    summary = _read_json(task_dir / "summary.json") or {}
    rows = summary.get("fixed") or []
    if not rows:
        return None
    opponents = list(dict.fromkeys(r["opponent"] for r in rows))
    variants = sorted({r["variant"] for r in rows}, key=variant_order)
    colors = colors or variant_colors(variants)
    by = {(r["variant"], r["opponent"]): r for r in rows}
    width = 0.8 / len(variants)
    fig, ax = plt.subplots(figsize=(max(7.5, 1.9 * len(opponents) + 3.5), 4.6))
    for j, v in enumerate(variants):
        xs, rates, lo, hi = [], [], [], []
        for i, o in enumerate(opponents):
            r = by.get((v, o))
            if r is None:
                continue
            wins, n = int(r["wins"]), int(r["n"])
            low, high = (
                (r["low"], r["high"]) if "low" in r and "high" in r else wilson_interval(wins, n)
            )
            rate = wins / n if n else float("nan")
            x = i - 0.4 + (j + 0.5) * width
            xs.append(x)
            rates.append(rate)
            lo.append(rate - low)
            hi.append(high - rate)
            seeds = r.get("per_seed") or []
            ax.scatter(
                np.full(len(seeds), x) + np.linspace(-0.25, 0.25, len(seeds)) * width,
                seeds,
                s=10,
                color="black",
                zorder=3,
                label="one seed" if (j, i) == (0, 0) and seeds else None,
            )
            ax.text(x, 0.015, f"{wins}/{n}", ha="center", va="bottom", fontsize=6.5, rotation=90)
        ax.bar(
            xs,
            rates,
            width=width * 0.92,
            yerr=[lo, hi],
            capsize=3,
            color=colors[v],
            alpha=0.85,
            label=f"{display(v)} ({by[(v, opponents[0])]['seeds']} seeds)"
            if (v, opponents[0]) in by
            else display(v),
        )
    ax.axhline(0.5, color="grey", lw=1, ls="--")
    ax.set_xticks(range(len(opponents)), [f"vs {display(o)}" for o in opponents])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("win rate (fraction of rounds; Wilson 95% CI)")
    ax.set_xlabel("fixed opponent (rounds pooled over seeds; bar text: wins/rounds)")
    ax.set_title(f"{task}: win rate against the fixed opponents")
    ax.legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def elo_over_seeds(
    task_dir: Path, path: Path, task: str, colors: Mapping[str, Any] | None = None
) -> Path | None:
    """Bradley-Terry Elo per variant: point and 95% interval of the bootstrap over training
    seeds (``ratings.algo_seeds``), the narrower one over rounds (``ratings.algo``) and the
    per-run ratings as labelled dots (``ratings.run``). ``None`` without seed ratings."""
    rr = _read_json(task_dir / "round_robin.json") or {}
    ratings = rr.get("ratings") or {}
    seeds_rows = ratings.get("algo_seeds") or []
    if not seeds_rows:
        return None
    algos: dict[str, str] = rr.get("algos") or {}
    pooled = {r["name"]: r for r in ratings.get("algo") or []}
    variants = sorted((r["name"] for r in seeds_rows), key=variant_order, reverse=True)
    by = {r["name"]: r for r in seeds_rows}
    colors = colors or variant_colors(variants)
    runs: dict[str, list[tuple[str, float]]] = defaultdict(list)
    for r in ratings.get("run") or []:
        v = algos.get(r["name"], r["name"].split("/")[0])
        runs[v].append((r["name"].split("/")[-1], float(r["rating"])))
    fig, ax = plt.subplots(figsize=(7.5, 0.75 * len(variants) + 1.9))
    for y, v in enumerate(variants):
        r = by[v]
        ax.errorbar(
            r["rating"],
            y,
            xerr=[[r["rating"] - r["low"]], [r["high"] - r["rating"]]],
            fmt="o",
            ms=7,
            capsize=5,
            lw=1.5,
            color=colors[v],
        )
        if v in pooled:
            p = pooled[v]
            ax.plot(
                [p["low"], p["high"]],
                [y + 0.18] * 2,
                color=colors[v],
                lw=4,
                alpha=0.45,
                solid_capstyle="butt",
            )
        for seed, elo in sorted(runs.get(v, [])):
            ax.plot(elo, y - 0.2, "o", ms=4, color="black")
            ax.annotate(
                seed,
                (elo, y - 0.2),
                xytext=(0, -9),
                textcoords="offset points",
                fontsize=6.5,
                ha="center",
            )
    # legend entries in grey: the colours are the variants'
    ax.errorbar(
        [],
        [],
        xerr=[[], []],
        fmt="o",
        capsize=5,
        color="dimgrey",
        label="over training seeds (95%, bootstrap)",
    )
    ax.plot([], [], color="dimgrey", lw=4, alpha=0.45, label="over rounds only (95%, bootstrap)")
    ax.plot([], [], "o", ms=4, color="black", label="one run (per-run table), seed below")
    ax.axvline(1000, color="grey", lw=1, ls="--")
    ax.set_yticks(range(len(variants)), [f"{display(v)} ({by[v]['seeds']})" for v in variants])
    ax.set_ylim(-0.7, len(variants) - 0.4)
    ax.set_xlabel("Bradley-Terry Elo (points; each table centred on 1000)")
    ax.set_ylabel("variant (training seeds)")
    ax.set_title(f"{task}: round-robin Elo, intervals over training seeds")
    ax.legend(fontsize=7.5, loc="best", framealpha=0.9)
    ax.grid(axis="x", alpha=0.3)
    return _save(fig, path)


def moving_average(y: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """``(centre index, mean)`` of every full ``window`` of ``y`` (``window`` shrinks to
    ``len(y)``); the index is 0-based and may be fractional."""
    w = max(1, min(window, len(y)))
    smooth = np.convolve(y, np.ones(w) / w, mode="valid")
    return np.arange(len(smooth)) + (w - 1) / 2.0, smooth


def _mean_over_seeds(curves: list[list[float]]) -> np.ndarray:
    n = min(len(c) for c in curves)
    return np.nanmean(np.array([c[:n] for c in curves], dtype=float), axis=0)


def training_curves(
    task_dir: Path,
    path: Path,
    task: str,
    colors: Mapping[str, Any] | None = None,
    window: int = 20,
) -> Path | None:
    """Mean over seeds of the team reward per training episode, per variant: a moving
    average over ``window`` episodes (at most a fifth of the shortest run) and the
    least-squares line of the unsmoothed mean.
    Battle tasks plot the mean of the two teams (self-play); other tasks one panel per
    group. ``None`` without episode logs."""
    logs = find_logs(task_dir)
    recs = {v: [read_log(p) for _, p in sorted(s.items())] for v, s in logs.items()}
    recs = {v: [r for r in rs if r] for v, rs in recs.items()}
    recs = {v: rs for v, rs in recs.items() if rs}
    if not recs:
        return None
    first = next(iter(recs.values()))[0][0]
    groups = [k[: -len("/reward")] for k in first if k.endswith("/reward")]
    signals: list[tuple[str, Callable[[dict[str, Any]], float]]]
    if task in BATTLE or len(groups) < 2:
        signals = [
            (
                "mean team reward per episode\n(sum over agents; mean of "
                + " and ".join(groups)
                + ")",
                lambda r: float(np.mean([r.get(f"{g}/reward", np.nan) for g in groups])),
            )
        ]
    else:
        signals = [
            (f"{g} team reward per episode\n(sum over agents)", lambda r, g=g: r[f"{g}/reward"])
            for g in groups
        ]
    variants = sorted(recs, key=variant_order)
    colors = colors or variant_colors(variants)
    # a short run (a smoke test) gets a window of a fifth of its episodes
    window = max(1, min(window, min(len(r) for rs in recs.values() for r in rs) // 5))
    fig, axes = plt.subplots(
        len(signals),
        2,
        figsize=(11.5, 4.4 * len(signals)),
        squeeze=False,
        gridspec_kw={"width_ratios": [1.35, 1.0]},
    )
    for (ax, zoom), (label, fn) in zip(axes, signals):
        start, zoom_y = 1, []
        for v in variants:
            per_seed = [[fn(r) for r in run] for run in recs[v]]
            y = _mean_over_seeds(per_seed)
            x = np.arange(1, len(y) + 1, dtype=float)
            ok = np.isfinite(y)
            if not ok.any():
                continue
            c = colors[v]
            xs, smooth = moving_average(y[ok], window)
            xs = x[ok][0] + xs
            slope = ""
            if ok.sum() >= 2 and np.ptp(x[ok]) > 0:
                a, b = np.polyfit(x[ok], y[ok], 1)
                ax.plot(x[ok], a * x[ok] + b, color=c, lw=1.2, ls="--")
                slope = f", LS slope {a:+.2f}/ep"
            ax.plot(x[ok], y[ok], color=c, lw=0.5, alpha=0.25)
            ax.plot(
                xs, smooth, color=c, lw=1.8, label=f"{display(v)} ({len(per_seed)} seeds{slope})"
            )
            # the later part of training on its own scale, with the seeds' spread
            start = max(start, int(len(y) // 4))
            seeds = [
                moving_average(np.asarray(c_[: len(y)], dtype=float), window)[1] for c_ in per_seed
            ]
            keep = xs >= start
            zoom.plot(xs[keep], smooth[keep], color=c, lw=1.8)
            if len(seeds) > 1 and all(len(sm) == len(smooth) for sm in seeds):
                lo, hi = np.nanmin(seeds, axis=0), np.nanmax(seeds, axis=0)
                zoom.fill_between(xs[keep], lo[keep], hi[keep], color=c, alpha=0.12, lw=0)
                zoom_y += [lo[keep], hi[keep]]
            zoom_y.append(smooth[keep])
        ax.plot([], [], color="black", lw=1.2, ls="--", label="least-squares line")
        ax.plot([], [], color="black", lw=0.6, alpha=0.3, label="unsmoothed mean")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="lower right", framealpha=0.9)
        if zoom_y:
            lo_, hi_ = np.nanmin(np.concatenate(zoom_y)), np.nanmax(np.concatenate(zoom_y))
            pad = 0.05 * (hi_ - lo_ or 1.0)
            zoom.set_ylim(lo_ - pad, hi_ + pad)
        zoom.set_title(
            f"from episode {start}, own scale (band: min-max of the seeds)", fontsize=9.5
        )
        zoom.set_ylabel(label.split("\n")[0])
        zoom.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel(f"training episode (moving average over {window} episodes)")
    axes[0, 0].set_title("whole run")
    fig.suptitle(f"{task}: training curves, mean over seeds")
    return _save(fig, path)


def gate_reports(task_dir: Path) -> dict[str, dict[int, dict[str, Any]]]:
    """``variant -> seed -> gate report`` from ``task_dir/gate``; a report without
    ``keep_fraction_by_episode`` gets it from the run's episode log when there is one."""
    out: dict[str, dict[int, dict[str, Any]]] = defaultdict(dict)
    for p in sorted((task_dir / "gate").glob("*_gate_report.json")):
        m = GATE_REPORT.match(p.name)
        if m:
            out[m["variant"]][int(m["seed"])] = json.loads(p.read_text())
    bins = [
        rows[0]["last"] - rows[0]["first"] + 1
        for seeds in out.values()
        for rep in seeds.values()
        if (rows := rep.get("keep_fraction_by_episode"))
    ]
    logs = find_logs(task_dir)
    for variant, seeds in out.items():
        for seed, rep in seeds.items():
            log = logs.get(variant, {}).get(seed)
            rep.setdefault("keep_fraction_by_episode", [])
            if not rep["keep_fraction_by_episode"] and log is not None:
                rep["keep_fraction_by_episode"] = keep_fraction_curve(
                    log, bins[0] if bins else DEFAULT_BIN
                )
                rep["curve_from_log"] = True
    return dict(out)


def _gate_curve_panel(ax: Any, reports: dict[str, dict[int, dict[str, Any]]], colors) -> None:
    for v, seeds in reports.items():
        curves = [r["keep_fraction_by_episode"] for r in seeds.values()]
        curves = [rows for rows in curves if rows]
        if not curves:
            continue
        for rows in curves:
            x = [(row["first"] + row["last"]) / 2 for row in rows]
            ax.plot(x, [row["keep"] for row in rows], color=colors[v], lw=0.8, alpha=0.35)
        n = min(len(rows) for rows in curves)
        x = [(row["first"] + row["last"]) / 2 for row in curves[0][:n]]
        y = np.mean([[row["keep"] for row in rows[:n]] for rows in curves], axis=0)
        label = f"{display(v)} ({len(curves)} of {len(seeds)} seeds)"
        ax.plot(x, y, "o-", color=colors[v], lw=2, ms=3.5, label=label)
    ax.set_xlabel("training episode (bin centre)")
    _finish_keep_axis(ax, "keep fraction of the gate (both groups)", "over training")


def _finish_keep_axis(ax: Any, ylabel: str, title: str) -> None:
    """Labels, the [0, 1] keep-probability range, grid and legend of a gate panel."""
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9.5)
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="center right", framealpha=0.9)


def _gate_distance_panel(
    ax: Any, reports: dict[str, dict[int, dict[str, Any]]], colors, note: str
) -> None:
    for v, seeds in reports.items():
        per = [
            {int(d): row["keep"] for d, row in r["by_distance"].items()}
            for r in seeds.values()
            if r.get("by_distance")
        ]
        if not per:
            continue
        for p in per:
            ax.plot(list(p), list(p.values()), ".", color=colors[v], ms=5, alpha=0.5)
        ds = sorted(set.intersection(*(set(p) for p in per)))
        y = [np.mean([p[d] for p in per]) for d in ds]
        label = f"{display(v)} ({len(per)} seeds)"
        ax.plot(ds, y, "o-", color=colors[v], lw=2, ms=4, label=label)
    ax.set_xlabel("neighbour distance (grid cells, |dx|+|dy|)")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    _finish_keep_axis(ax, "mean keep probability", f"by neighbour distance ({note})")


def _gate_contact_panel(
    ax: Any, reports: dict[str, dict[int, dict[str, Any]]], colors, note: str
) -> None:
    w = 0.8 / len(reports)
    for j, (v, seeds) in enumerate(reports.items()):
        for k, key in enumerate(("False", "True")):
            vals = [
                r["by_contact"][key]["keep"]
                for r in seeds.values()
                if key in (r.get("by_contact") or {})
            ]
            if vals:
                x = k - 0.4 + (j + 0.5) * w
                ax.bar(x, np.mean(vals), width=w * 0.9, color=colors[v], alpha=0.85)
                ax.plot(np.full(len(vals), x), vals, ".", color="black", ms=4)
    ax.set_xticks([0, 1], ["no enemy\nadjacent", "enemy\nadjacent"])
    ax.set_ylabel("mean keep probability")
    ax.set_title(f"by enemy contact\n({note})", fontsize=9.5)
    ax.set_ylim(0, 1.03)
    ax.grid(axis="y", alpha=0.3)


def gate_keep(
    task_dir: Path, path: Path, task: str, colors: Mapping[str, Any] | None = None
) -> Path | None:
    """Panels of the gate reports, each drawn when some report holds its data: keep fraction
    over training (per bin of episodes; mean over seeds bold, each seed faint), keep
    probability by neighbour distance and by contact with an enemy (an enemy within one
    cell; mean over seeds, each seed a dot). ``None`` without gate reports."""
    reports = gate_reports(task_dir)
    reports = {v: reports[v] for v in sorted(reports, key=variant_order)}
    all_reports = [r for seeds in reports.values() for r in seeds.values()]
    colors = colors or variant_colors(reports)
    kinds = {
        "curve": "keep_fraction_by_episode",
        "distance": "by_distance",
        "contact": "by_contact",
    }
    panels = [p for p, key in kinds.items() if any(r.get(key) for r in all_reports)]
    if not panels:
        return None
    widths = {"curve": 1.5, "distance": 1.1, "contact": 0.7}
    fig, axes = plt.subplots(
        1,
        len(panels),
        figsize=(3.6 * sum(widths[p] for p in panels), 4.4),
        gridspec_kw={"width_ratios": [widths[p] for p in panels]},
        squeeze=False,
    )
    ax_of = dict(zip(panels, axes[0]))
    which = all_reports[0].get("which", "final")
    note = f"{which} checkpoint vs {display(str(all_reports[0].get('opponent', '?')))}"
    if "curve" in ax_of:
        _gate_curve_panel(ax_of["curve"], reports, colors)
    if "distance" in ax_of:
        _gate_distance_panel(ax_of["distance"], reports, colors, note)
    if "contact" in ax_of:
        _gate_contact_panel(ax_of["contact"], reports, colors, note)
    fig.suptitle(f"{task}: which neighbours the GAMFQ gate keeps (faint lines, dots: one seed)")
    return _save(fig, path)


MAKERS: dict[str, Callable[..., Path | None]] = {
    "faceoff_bars": faceoff_bars,
    "elo_over_seeds": elo_over_seeds,
    "training_curves": training_curves,
    "gate_keep": gate_keep,
}
"""Figure name -> function ``(task folder, PNG path, task, colours) -> path or None``."""
NEEDS = {
    "faceoff_bars": "summary.json with 'fixed' rows",
    "elo_over_seeds": "round_robin.json with ratings.algo_seeds",
    "training_curves": "runs/<variant>/s<seed>/episodes.jsonl[.gz]",
    "gate_keep": "gate/<variant>_s<seed>_gate_report.json",
}
"""What each figure reads, for the note on a skipped one."""


def make_figures(results: Path, out: Path) -> list[Path]:
    """Every figure of every task folder under ``results`` into ``out``; a figure whose
    inputs are missing is skipped with a note on stderr. Returns the paths written."""
    written = []
    for task_dir in find_tasks(results):
        task = task_dir.name
        colors = variant_colors(task_variants(task_dir))
        for name, make in MAKERS.items():
            path = make(task_dir, out / f"{task}_{name}.png", task, colors)
            if path is None:
                print(f"skip {task}_{name}.png: no {NEEDS[name]} in {task_dir}", file=sys.stderr)
            else:
                written.append(path)
                print(path)
    return written


def main(argv: list[str] | None = None) -> int:
    """Write the figures; exit code 2 when ``--results`` holds no task folder."""
    args = parse_args(argv)
    results = Path(args.results)
    if not find_tasks(results):
        what = "not found" if not results.is_dir() else "holds no task folder"
        print(f"error: results folder {results} {what}", file=sys.stderr)
        return 2
    make_figures(results, Path(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
