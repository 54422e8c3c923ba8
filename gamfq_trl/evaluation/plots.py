"""Result figures as PNG files (matplotlib, Agg backend; no display needed).

Each function writes one figure to ``path`` (parent folders are created) and returns the
path. Rows are plain mappings so that they can come straight from a CSV/JSON of results.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .stats import wilson_interval  # noqa: E402

__all__ = ["plot_faceoff_bars", "plot_radius_ablation", "plot_training_curves"]

Row = Mapping[str, Any]


def _save(fig: Any, path: str | Path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def plot_training_curves(
    curves: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    path: str | Path,
    title: str = "Training reward",
    ylabel: str = "total reward",
) -> Path:
    """Reward per episode of each algorithm, with its least-squares line.

    ``curves[name] = (episodes, rewards)``; the fitted line ``reward ~ a * episode + b``
    (``numpy.polyfit`` of degree 1) is drawn in the same colour, as in the paper's Fig. 3.

    >>> plot_training_curves({"gamfq": ([0, 1, 2], [1.0, 2.0, 2.5])}, "out/curves.png")
    ... # doctest: +SKIP
    """
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, (episodes, rewards) in curves.items():
        x = np.asarray(episodes, dtype=float)
        y = np.asarray(rewards, dtype=float)
        (line,) = ax.plot(x, y, alpha=0.35, lw=1, label=f"{name}")
        if len(x) >= 2 and np.ptp(x) > 0:
            a, b = np.polyfit(x, y, 1)
            ax.plot(x, a * x + b, color=line.get_color(), lw=2, label=f"{name} (LS fit)")
    ax.set_xlabel("episode")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_faceoff_bars(
    rows: Sequence[Row], path: str | Path, title: str = "Face-off win rate", z: float = 1.96
) -> Path:
    """Win-rate bars with Wilson error bars.

    Each row needs ``"label"``, ``"wins"`` and ``"n"`` (rounds); an optional ``"draws"`` is
    printed on the bar. The bar is ``wins / n`` and the error bar the Wilson interval.

    >>> plot_faceoff_bars([{"label": "gamfq vs mfq", "wins": 7, "n": 10}], "out/bars.png")
    ... # doctest: +SKIP
    """
    labels = [str(r["label"]) for r in rows]
    wins = [int(r["wins"]) for r in rows]
    ns = [int(r["n"]) for r in rows]
    rates = np.array([w / n if n else np.nan for w, n in zip(wins, ns)])
    cis = np.array([wilson_interval(w, n, z) for w, n in zip(wins, ns)]).reshape(-1, 2)
    yerr = np.stack([rates - cis[:, 0], cis[:, 1] - rates]) if len(rows) else None
    fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(rows) + 2), 4.5))
    x = np.arange(len(rows))
    ax.bar(x, rates, yerr=yerr, capsize=4, color="tab:blue", alpha=0.8)
    for i, r in enumerate(rows):
        note = f"{wins[i]}/{ns[i]}" + (f" ({int(r['draws'])} d)" if "draws" in r else "")
        ax.text(i, 0.02, note, ha="center", va="bottom", fontsize=8, color="white")
    ax.axhline(0.5, color="grey", lw=1, ls="--")
    ax.set_xticks(x, labels, rotation=20, ha="right")
    ax.set_ylim(0, 1)
    ax.set_ylabel("win rate (95% Wilson CI)")
    ax.set_title(title)
    return _save(fig, path)


def plot_radius_ablation(
    rows: Sequence[Row],
    path: str | Path,
    metric: str = "metric",
    title: str = "Observation radius ablation",
) -> Path:
    """A metric against the observation radius R, one line per ``"label"``, with error bars.

    Each row needs ``"radius"`` and ``"mean"``, and either ``"low"``/``"high"`` (an
    interval) or ``"err"`` (a symmetric half-width); ``"label"`` groups rows into series.

    >>> plot_radius_ablation([{"radius": 4, "mean": 0.6, "err": 0.1}], "out/r.png")
    ... # doctest: +SKIP
    """
    series: dict[str, list[Row]] = {}
    for r in rows:
        series.setdefault(str(r.get("label", metric)), []).append(r)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for label, rs in series.items():
        rs = sorted(rs, key=lambda r: float(r["radius"]))
        x = np.array([float(r["radius"]) for r in rs])
        y = np.array([float(r["mean"]) for r in rs])
        if all("low" in r and "high" in r for r in rs):
            lo = y - np.array([float(r["low"]) for r in rs])
            hi = np.array([float(r["high"]) for r in rs]) - y
        else:
            lo = hi = np.array([float(r.get("err", 0.0)) for r in rs])
        ax.errorbar(x, y, yerr=np.stack([lo, hi]), marker="o", capsize=4, label=label)
    ax.set_xlabel("observation radius R")
    ax.set_ylabel(metric)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)
