"""A Markdown report over a folder of training runs, with PNG figures beside it.

:func:`build_report` finds every run directory (``checkpoints/*.pt``) under a folder and
writes one Markdown file with: a table of the runs, training curves per task (team reward
per episode, averaged over seeds, with a least-squares line per algorithm), face-off bars
from any face-off JSONs found in the folder (optionally playing a quick face-off of each
run against ``random``/``chaser``/``scripted`` first), a radius ablation figure when runs of a task
differ in ``env.radius``, and the study summaries (``summary.md`` of ``scripts/reproduce.py
evaluate``) and round-robin tables found in the folder.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from .faceoff import FaceoffResult, faceoff, load_faceoff_json
from .plots import plot_faceoff_bars, plot_radius_ablation, plot_training_curves
from .roles import role_records
from .runs import FIXED_OPPONENTS, find_run_dirs
from .stats import wilson_interval

__all__ = ["RunInfo", "build_report", "collect_runs", "final_reward", "rebase_links"]

BATTLE = ("battle", "battle_gathering", "multibattle")


class RunInfo(dict):
    """One run's facts for the report (a dict: ``path``, ``rel``, ``algo``, ``task``,
    ``seed``, ``radius``, ``groups``, ``episodes``, ``final`` (group -> final reward),
    ``curve`` (group -> rewards per episode), ``checkpoints``)."""


def final_reward(rewards: list[float], fraction: float = 0.1) -> float:
    """Mean of the last ``fraction`` of ``rewards`` (at least one value; nan when empty)."""
    if not rewards:
        return math.nan
    n = max(1, int(round(len(rewards) * fraction)))
    return float(np.mean(rewards[-n:]))


def _config(run: Path) -> dict[str, Any] | None:
    from gamfq_trl.training.checkpoint import read_checkpoint

    for name in ("final", "last", "best"):
        p = run / "checkpoints" / f"{name}.pt"
        if p.is_file():
            try:
                return read_checkpoint(p)["config"]
            except (ValueError, KeyError):
                continue
    # a run copied without its checkpoints (results/reproduction keeps no .pt files in git):
    # the Hydra config that trained it
    hydra_cfg = run / ".hydra" / "config.yaml"
    if hydra_cfg.is_file():
        from omegaconf import OmegaConf

        return OmegaConf.to_container(OmegaConf.load(hydra_cfg), resolve=True)
    return None


def _run_dirs(root: Path) -> list[Path]:
    """Run folders under ``root``: with checkpoints, or with an episode log (plain or
    ``.gz``) and the Hydra config beside it (a copy without checkpoints)."""
    from gamfq_trl.training.episode_stats import find_episode_log

    dirs = set(find_run_dirs(root))
    for cfg in root.rglob(".hydra/config.yaml"):
        d = cfg.parent.parent
        if find_episode_log(d) is not None:
            dirs.add(d)
    return sorted(dirs)


def _effective_radius(task: str, radius: int | None, group: str) -> int:
    """The R a run's first group observed with (the task default when unset)."""
    from gamfq_trl.envs import make_task

    try:
        return int(make_task(task, radius=radius).group_radius(group))
    except (ValueError, TypeError):
        return int(radius) if radius is not None else 6


def collect_runs(root: str | Path) -> list[RunInfo]:
    """Facts of every readable run under ``root``: runs with checkpoints, and copies that keep
    only the episode log (``episodes.jsonl`` or ``episodes.jsonl.gz``) and
    ``.hydra/config.yaml`` (unreadable checkpoints are skipped)."""
    from gamfq_trl.envs import group_names
    from gamfq_trl.training.episode_stats import find_episode_log, read_episode_log

    root = Path(root)
    runs = []
    for d in _run_dirs(root):
        cfg = _config(d)
        if cfg is None:
            continue
        task = cfg["env"]["task"]
        groups = list(group_names(task))
        log = find_episode_log(d)
        recs = read_episode_log(log) if log is not None else []
        curve = {g: [float(r.get(f"{g}/reward", math.nan)) for r in recs] for g in groups}
        runs.append(
            RunInfo(
                path=d,
                rel=str(d.relative_to(root)) if d != root else ".",
                algo=cfg["algo"]["name"],
                task=task,
                seed=cfg.get("seed"),
                radius=_effective_radius(task, cfg["env"].get("radius"), groups[0]),
                groups=groups,
                episodes=len(recs),
                final={g: final_reward(curve[g]) for g in groups},
                curve=curve,
                checkpoints=sorted(p.stem for p in (d / "checkpoints").glob("*.pt")),
            )
        )
    return runs


def _mean_curve(curves: list[list[float]]) -> tuple[list[float], list[float]]:
    n = min(len(c) for c in curves)
    if n == 0:
        return [], []
    y = np.nanmean(np.array([c[:n] for c in curves]), axis=0)
    return list(range(1, n + 1)), [float(v) for v in y]


def _team_curve(run: RunInfo) -> list[float]:
    """Battle tasks: mean of the two teams' rewards per episode (self-play, symmetric)."""
    c = [run["curve"][g] for g in run["groups"]]
    return [float(np.mean(v)) for v in zip(*c)]


def _fmt(x: Any, digits: int = 1) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return "nan" if math.isnan(x) else f"{x:.{digits}f}"
    return str(x)


def _curve_figures(runs: list[RunInfo], out_dir: Path) -> list[tuple[str, Path]]:
    figs = []
    for task in sorted({r["task"] for r in runs}):
        task_runs = [r for r in runs if r["task"] == task and r["episodes"] > 0]
        if not task_runs:
            continue
        series = [("team", _team_curve)] if task in BATTLE else []
        if task not in BATTLE:
            for g in task_runs[0]["groups"]:
                series.append((g, lambda r, g=g: r["curve"][g]))
        for name, fn in series:
            curves: dict[str, tuple[list[float], list[float]]] = {}
            by_algo: dict[str, list[list[float]]] = defaultdict(list)
            for r in task_runs:
                by_algo[r["algo"]].append(fn(r))
            for algo, cs in sorted(by_algo.items()):
                curves[f"{algo} (n={len(cs)})"] = _mean_curve(cs)
            label = "mean team reward" if name == "team" else f"{name} team reward"
            path = plot_training_curves(
                curves,
                out_dir / f"curves_{task}_{name}.png",
                title=f"{task}: {label} per episode (mean over seeds)",
                ylabel=label,
            )
            figs.append((f"{task}, {label}", path))
    return figs


def _quick_faceoffs(
    runs: list[RunInfo], opponent: str, rounds: int, which: str, num_envs: int, out_dir: Path
) -> None:
    from tqdm.auto import tqdm

    for r in tqdm(runs, desc=f"face-offs vs {opponent}"):
        res = faceoff(
            r["path"], opponent, rounds=rounds, num_envs=num_envs, which=which, progress=False
        )
        res.to_json(
            out_dir / "faceoffs" / f"faceoff_{r['rel'].replace('/', '_')}_vs_{opponent}.json"
        )


def _load_faceoffs(root: Path) -> list[tuple[Path, FaceoffResult]]:
    out = []
    for p in sorted(root.rglob("faceoff*.json")):
        try:
            out.append((p, load_faceoff_json(p)))
        except (ValueError, KeyError, TypeError, json.JSONDecodeError):
            continue
    return out


def _ablation_rows(
    runs: list[RunInfo], faceoffs: list[tuple[Path, FaceoffResult]]
) -> tuple[list[dict[str, Any]], str]:
    """Performance against R per algorithm: win rate vs a fixed opponent if every run has
    a face-off against it (``scripted`` first, then ``chaser``, then ``random``), else the
    final team reward; mean and standard error over seeds. On predator-prey, where the
    fraction rule holds every side-swapped win rate at 0.5, the face-off score is instead
    the mean steps the run's predators take to clear the opponent's prey (fewer is better).
    A run that repeats another's config and episode log (a study's copy of the same
    training, e.g. the radius study's R = 6 runs and the main study's) counts once."""
    runs = _distinct_runs(runs)
    met: dict[str, dict[str, FaceoffResult]] = defaultdict(dict)
    for _, f in faceoffs:
        if f.path1 and f.algo2 in FIXED_OPPONENTS:
            met[str(Path(f.path1).resolve())][f.algo2] = f
    played = [set(met.get(str(Path(r["path"]).resolve()), {})) for r in runs]
    common = set.intersection(*played) if played else set()
    opp = next((o for o in ("scripted", "chaser", "random") if o in common), None)
    by_role = bool(runs) and all(r["task"] == "predator_prey" for r in runs)
    if opp is None:
        metric = "final team reward (last 10% of episodes)"
    elif by_role:
        metric = f"steps our predators take to clear {opp}'s prey"
    else:
        metric = f"win rate vs {opp}"
    groups: dict[tuple[str, Any], list[float]] = defaultdict(list)
    for r in runs:
        if opp is not None:
            f = met[str(Path(r["path"]).resolve())][opp]
            if by_role:
                recs = role_records(f)
                steps = [
                    s["length"] for run, role, s in recs if (run, role) == (f.side1, "predator")
                ]
                v = float(np.mean(steps)) if steps else math.nan
            else:
                s = f.summary()
                v = s["wins"] / s["rounds"] if s["rounds"] else math.nan
        else:
            v = float(np.nanmean(list(r["final"].values())))
        groups[(r["algo"], r["radius"])].append(v)
    rows = []
    for (algo, radius), vals in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1])):
        arr = np.array(vals, dtype=float)
        err = float(arr.std(ddof=1) / math.sqrt(len(arr))) if len(arr) > 1 else 0.0
        rows.append(
            {
                "label": algo,
                "radius": radius,
                "mean": float(np.nanmean(arr)),
                "err": err,
                "n": len(arr),
            }
        )
    return rows, metric


def _distinct_runs(runs: list[RunInfo]) -> list[RunInfo]:
    """``runs`` without the repeats of an earlier one: the same algorithm, task, seed and
    R and the same episode log (curve for curve)."""
    seen, out = set(), []
    for r in runs:
        key = (r["algo"], r["task"], r["seed"], r["radius"], repr(r["curve"]))
        if key not in seen:
            seen.add(key)
            out.append(r)
    return out


_LINK = re.compile(r"(!?\[[^\]]*\]\()([^)\s]+)(\))")


def rebase_links(text: str, src_dir: Path, out_dir: Path) -> str:
    """``text`` (Markdown written in ``src_dir``) with its relative link and image targets
    rewritten relative to ``out_dir``, where it is embedded: a study's ``summary.md`` names
    its figures beside it (``faceoff_bars.png``), which from the report's folder is another
    file, or none. URLs, absolute paths and ``#anchors`` are kept.

    Example:
        >>> rebase_links("![bars](bars.png)", Path("out/radius/battle"), Path("out"))
        '![bars](radius/battle/bars.png)'
    """

    def fix(m: re.Match[str]) -> str:
        target = m.group(2)
        if re.match(r"^([a-z][a-z0-9+.-]*:|/|#)", target, flags=re.I):
            return m.group(0)
        new = os.path.relpath(Path(src_dir).resolve() / target, Path(out_dir).resolve())
        return f"{m.group(1)}{Path(new).as_posix()}{m.group(3)}"

    return _LINK.sub(fix, text)


def build_report(
    root: str | Path,
    out: str | Path | None = None,
    faceoff_rounds: int = 0,
    opponent: str = "scripted",
    which: str = "final",
    num_envs: int = 8,
) -> Path:
    """Write the report of the runs under ``root`` to ``out`` (default
    ``<root>/report.md``) with its PNGs beside it; return the Markdown path.

    With ``faceoff_rounds > 0`` each run first plays that many rounds against ``opponent``
    (JSONs saved under ``<out dir>/faceoffs/``).
    """
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"{root}: not a directory (expected a folder of training runs)")
    out = Path(out) if out is not None else root / "report.md"
    out_dir = out.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = collect_runs(root)
    if not runs:
        raise ValueError(f"{root}: no run directories with readable checkpoints found")
    if faceoff_rounds > 0:
        _quick_faceoffs(runs, opponent, faceoff_rounds, which, num_envs, out_dir)
    lines = [f"# Evaluation report: `{root}`", "", f"{len(runs)} runs.", ""]
    lines += ["## Runs", ""]
    lines += [
        "| run | algo | task | seed | R | episodes | final reward (last 10%) | checkpoints |",
        "|---|---|---|---:|---:|---:|---|---|",
    ]
    for r in runs:
        fin = ", ".join(f"{g} {_fmt(v)}" for g, v in r["final"].items())
        lines.append(
            f"| `{r['rel']}` | {r['algo']} | {r['task']} | {_fmt(r['seed'])} "
            f"| {r['radius']} "
            f"| {r['episodes']} | {fin} | {', '.join(r['checkpoints'])} |"
        )
    figs = _curve_figures(runs, out_dir)
    if figs:
        lines += ["", "## Training curves", ""]
        lines += [
            "Team reward per episode, averaged over seeds; thick line: least-squares fit.",
            "",
        ]
        for title, p in figs:
            lines += [f"![{title}]({p.name})", ""]
    found = dict(_load_faceoffs(root.resolve()))
    found.update(_load_faceoffs(out_dir.resolve()))
    faceoffs = sorted(found.items(), key=lambda kv: str(kv[0]))
    if faceoffs:
        lines += ["", "## Face-offs", ""]
        lines += ["| side 1 | side 2 | task | rounds | W-D-L (side 1) | win rate (95% CI) |"]
        lines += ["|---|---|---|---:|---|---|"]
        bars = []
        for _, f in faceoffs:
            s = f.summary()
            lo, hi = wilson_interval(s["wins"], s["rounds"])
            rule = f" ({f.rule})" if f.rule else ""
            lines.append(
                f"| `{f.side1}` | `{f.side2}` | {f.task}{rule} | {s['rounds']} | "
                f"{s['wins']}-{s['draws']}-{s['losses']} | {s['win_rate']:.2f} "
                f"({lo:.2f}-{hi:.2f}) |"
            )
            bars.append(
                {
                    "label": f"{f.side1} v {f.side2}",
                    "wins": s["wins"],
                    "n": s["rounds"],
                    "draws": s["draws"],
                }
            )
        p = plot_faceoff_bars(bars[:40], out_dir / "faceoff_bars.png")
        lines += ["", f"![face-off win rates]({p.name})", ""]
    for task in sorted({r["task"] for r in runs}):
        task_runs = [r for r in runs if r["task"] == task]
        if len({r["radius"] for r in task_runs}) < 2:
            continue
        rows, metric = _ablation_rows(task_runs, faceoffs)
        p = plot_radius_ablation(
            rows,
            out_dir / f"radius_ablation_{task}.png",
            metric=metric,
            title=f"{task}: observation radius ablation (mean +- s.e. over seeds)",
        )
        lines += ["", f"## Radius ablation ({task})", "", f"Metric: {metric}.", ""]
        lines += ["| algo | R | mean | s.e. | seeds |", "|---|---:|---:|---:|---:|"]
        for r in rows:
            lines.append(
                f"| {r['label']} | {r['radius']} | {r['mean']:.3f} | {r['err']:.3f} | {r['n']} |"
            )
        lines += ["", f"![radius ablation]({p.name})", ""]
    for md in sorted(root.rglob("summary.md")):  # a study's tables (reproduce.py evaluate)
        text = re.sub(r"\A# .*\n", "", md.read_text())  # its title: the section names the file
        body = re.sub(r"^(#+) ", r"#\1 ", text, flags=re.M)
        body = rebase_links(body, md.parent, out_dir)
        lines += ["", f"## Study summary (`{md.relative_to(root)}`)", "", body]
    for md in sorted(root.rglob("round_robin.md")):
        body = re.sub(r"^(#+) ", r"#\1 ", md.read_text(), flags=re.M)
        body = rebase_links(body, md.parent, out_dir)
        lines += ["", f"## Round-robin (`{md.relative_to(root)}`)", "", body]
    out.write_text("\n".join(lines) + "\n")
    return out
