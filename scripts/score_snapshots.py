"""Learning curve of a run against fixed opponents: face-offs of its policy snapshots
(``train.snapshot_every``) against each rung of the ladder.

    python scripts/score_snapshots.py RUN [RUN ...] --opponents chaser,scripted --every 50

For every run and every snapshot ``checkpoints/epNNNNN.pt`` whose episode is a multiple of
``--every`` (plus ``final``), plays ``--rounds`` greedy side-swapped rounds per opponent and
writes ``<out>/<parent>_<run>[_<weights>]_curve.csv`` (episode, opponent, wins, rounds, win rate, Wilson 95%,
attack accuracy, reach use) and a PNG of the win rates. Rows already in the CSV are not
played again, so the command can be rerun as a run progresses.
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from pathlib import Path

import torch

FIELDS = ["episode", "which", "opponent", "wins", "draws", "rounds", "win_rate", "win_low",
          "win_high", "attack_accuracy", "reach_use", "mean_length"]  # fmt: skip


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+", help="training run directories")
    p.add_argument("--opponents", default="random,chaser,scripted")
    p.add_argument("--every", type=int, default=50, help="score every N-th episode snapshot")
    p.add_argument("--rounds", type=int, default=20, help="rounds per face-off")
    p.add_argument("--out", default=None, help="output folder (default: each run's folder)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--weights",
        choices=("online", "target"),
        default=None,
        help="network weights trained runs play with (default: each run's train.eval_weights)",
    )
    return p.parse_args(argv)


def snapshots(run: Path, every: int) -> list[tuple[int, str]]:
    """``(episode, which)`` of the run's snapshots to score, in episode order."""
    out = []
    for path in sorted((run / "checkpoints").glob("ep*.pt")):
        m = re.fullmatch(r"ep(\d+)", path.stem)
        if m and int(m.group(1)) % every == 0:
            out.append((int(m.group(1)), path.stem))
    if (run / "checkpoints" / "final.pt").exists():
        from gamfq_trl.training import read_checkpoint

        episode = int(read_checkpoint(run / "checkpoints" / "final.pt")["counters"]["episodes"])
        if all(e != episode for e, _ in out):
            out.append((episode, "final"))
    return out


def score_run(run: Path, args: argparse.Namespace, opponents: list[str]) -> Path:
    """Score every due snapshot of ``run``; return the CSV path."""
    from gamfq_trl.evaluation.faceoff import faceoff
    from gamfq_trl.evaluation.runs import load_run

    out_dir = Path(args.out) if args.out else run
    out_dir.mkdir(parents=True, exist_ok=True)
    name = f"{run.parent.name}_{run.name}" + (f"_{args.weights}" if args.weights else "")
    path = out_dir / f"{name}_curve.csv"
    rows: list[dict] = []
    if path.exists():
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    done = {(r["which"], r["opponent"]) for r in rows}
    for episode, which in snapshots(run, args.every):
        for opp in opponents:
            if (which, opp) in done:
                continue
            side = load_run(run, which, args.weights)
            s = faceoff(side, opp, rounds=args.rounds, seed=args.seed, progress=False).summary()
            rows.append(
                {
                    "episode": episode,
                    "which": which,
                    "opponent": opp,
                    "wins": s["wins"],
                    "draws": s["draws"],
                    "rounds": s["rounds"],
                    "win_rate": round(s["win_rate"], 4),
                    "win_low": round(s["win_low"], 4),
                    "win_high": round(s["win_high"], 4),
                    "attack_accuracy": s.get("side1_attack_accuracy"),
                    "reach_use": s.get("side1_reach_use"),
                    "mean_length": round(s["mean_length"], 1),
                }
            )
            print(f"{name} {which} vs {opp}: {s['wins']}/{s['rounds']}", flush=True)
            with open(path, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=FIELDS)
                w.writeheader()
                w.writerows(rows)
    _plot(rows, out_dir / f"{name}_curve.png", name)
    return path


def _plot(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for opp in dict.fromkeys(r["opponent"] for r in rows):
        pts = sorted(
            (int(r["episode"]), float(r["win_rate"])) for r in rows if r["opponent"] == opp
        )
        ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=f"vs {opp}")
    ax.set_xlabel("episode")
    ax.set_ylabel("win rate (greedy, sides swapped)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Score every run; return the exit code."""
    args = parse_args(argv)
    torch.set_num_threads(1)
    opponents = [o for o in args.opponents.split(",") if o]
    for run in args.runs:
        if not (Path(run) / "checkpoints").is_dir():
            print(f"error: {run}: no checkpoints/ folder (a training run dir)", file=sys.stderr)
            return 2
    for run in args.runs:
        print(f"wrote {score_run(Path(run), args, opponents)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
