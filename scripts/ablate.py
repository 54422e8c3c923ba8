"""Resumable one-change-at-a-time ablation: train each variant with several seeds, score every
final policy by greedy side-swapped face-offs against the fixed ladder, write one table.

    python scripts/ablate.py --study learning --jobs 2           # the docs/learning.md table
    python scripts/ablate.py --study learning --only base,no_shared --seeds 0 1
    python scripts/ablate.py --list                              # the studies and variants

Each run lives in ``<root>/<variant>/s<seed>`` (default root ``runs/ablate/<study>``); a run
with ``checkpoints/final.pt`` is not trained again, a run with only ``last.pt`` resumes, and a
face-off whose JSON exists is not played again, so rerunning the command after a cut session
continues where it stopped. The table (``<out>/<study>.csv`` and ``.md``) has one row per
variant, pooling every scored seed found under its folder: seeds, win rates against each rung with Wilson 95% intervals over all rounds of all
seeds, attack accuracy, training wall time.
"""

from __future__ import annotations

import argparse
import csv
import json
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# Every variant of a study is the study's base plus the listed overrides (one change each).
STUDIES: dict[str, dict[str, list[str]]] = {
    "learning": {
        "base": [],
        "paper_kill_reward": ["env.kill_reward=200"],
        "no_shared": ["train.shared_network=false"],
        "no_view": ["algo.view_grid=false", "env.view_grid=false"],
        "conv_view": ["algo.view_encoder=conv"],
        "lstm": ["algo.recurrent=true"],
        "lr_1e-4": ["algo.lr=1e-4"],
        "boltzmann_target": ["algo.target=boltzmann"],
        "boltzmann_explore": ["algo.temperature_start=1.0", "algo.temperature_end=0.05"],
        "batch_32": ["train.batch_size=32"],
        "n_step_5": ["train.n_step=5"],
        "tau_0.05": ["algo.tau=0.05"],
        "gamma_0.9": ["algo.gamma=0.9"],
    },
    # GAMFQ's gate on battle (issue 11): the default score_budget gate against the paper's
    # straight-through one, on the learning study's recipe
    "gate": {
        "base": [],
        "paper_gate": ["algo.gate=paper"],
    },
    # the same changes measured first with the paper's kill reward of 200 (before the reward
    # was found to matter): every variant lost every round to chaser and scripted
    "learning_kill200": {
        "base": [],
        "no_shared": ["train.shared_network=false"],
        "no_view": ["algo.view_grid=false", "env.view_grid=false"],
        "tau_0.05": ["algo.tau=0.05"],
        "n_step_5": ["train.n_step=5"],
    },
}
# the learning study's base: the recipe of docs/learning.md, spelled out so the study does not
# move when the defaults do
RECIPE = [
    "algo=mfq",
    "algo.view_grid=true",
    "env.view_grid=true",
    "algo.view_encoder=mlp",
    "algo.recurrent=false",
    "algo.lr=5e-4",
    "algo.target=double",
    "algo.temperature_start=0",
    "algo.temperature_end=0",
    "train.shared_network=true",
    "train.batch_size=20",
    "env.attack_opponent_reward=0.2",  # MAgent2's; battle's default is 0.5 since 2026-12-24
    "env.kill_reward=5",  # last: learning_kill200 replaces it
]
STUDY_BASE: dict[str, list[str]] = {
    "learning": [*RECIPE, "train.episodes=150"],
    "gate": ["algo=gamfq", *RECIPE[1:], "train.episodes=150"],
    "learning_kill200": [
        *RECIPE[:-1],
        "env.kill_reward=200",
        "algo.reward_scale=0.01",
        "train.episodes=150",
    ],
}
LADDER = ("random", "chaser", "scripted")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--study", default="learning", help=f"one of {', '.join(STUDIES)}")
    p.add_argument("--only", default="", help="comma-separated variants (default: all)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--jobs", type=int, default=2, help="runs trained at once (default 2)")
    p.add_argument("--rounds", type=int, default=40, help="face-off rounds per opponent")
    p.add_argument("--opponents", default=",".join(LADDER))
    p.add_argument("--root", default=None, help="run folder (default runs/ablate/<study>)")
    p.add_argument("--out", default="results/ablations", help="table folder")
    p.add_argument("--extra", nargs="*", default=[], help="overrides added to every run")
    p.add_argument("--train-only", action="store_true", help="train, score nothing")
    p.add_argument("--list", action="store_true", help="print the studies and exit")
    return p.parse_args(argv)


# exit codes of a train.py stopped by a signal (128 + the signal; 130 also after a second
# Ctrl-C): it keeps a checkpoint to resume from
STOPPED_BY = {128 + signal.SIGTERM: "SIGTERM", 128 + signal.SIGINT: "SIGINT"}


# what train_run sets unless the overrides do: one thread, no logger, no in-training evaluation
RUN_DEFAULTS = {"logger": "none", "train.threads": "1", "train.eval_every": "0"}


def train_arguments(run_dir: Path, overrides: list[str], seed: int) -> list[str]:
    """The ``scripts/train.py`` arguments :func:`train_run` starts a run with: the overrides,
    the seed, :data:`RUN_DEFAULTS` for the keys the overrides leave unset, the run directory."""
    given = {o.split("=", 1)[0] for o in overrides}
    defaults = [f"{k}={v}" for k, v in RUN_DEFAULTS.items() if k not in given]
    return [*overrides, f"seed={seed}", *defaults, f"hydra.run.dir={run_dir}"]


def _task_overrides(args: list[str]) -> list[str]:
    """The overrides Hydra records in ``.hydra/overrides.yaml``: all but ``hydra.*`` and the
    resume path (a resumed run is the same run)."""
    return sorted(a for a in args if not a.startswith(("hydra.", "train.resume=")))


def check_same_run(run_dir: Path, args: list[str]) -> None:
    """Refuse to skip or resume a run that was started with other overrides: a rerun with a
    changed command would otherwise reuse (or continue) a different experiment silently."""
    recorded = run_dir / ".hydra" / "overrides.yaml"
    if not recorded.is_file():
        return
    import yaml

    had = _task_overrides(yaml.safe_load(recorded.read_text()) or [])
    want = _task_overrides(args)
    if had != want:
        extra = sorted(set(want) - set(had)) or "-"
        missing = sorted(set(had) - set(want)) or "-"
        raise RuntimeError(
            f"{run_dir} was started with other overrides (now adds {extra}, drops {missing}): "
            "pass another root, or delete that run to train it again"
        )


def train_run(run_dir: Path, overrides: list[str], seed: int) -> float:
    """Train (or resume, or skip) one run; return its training wall time in seconds. A run
    whose recorded overrides differ from these fails with a one-line error instead."""
    ckpt = run_dir / "checkpoints"
    args = train_arguments(run_dir, overrides, seed)
    check_same_run(run_dir, args)
    if not (ckpt / "final.pt").exists():
        if (ckpt / "last.pt").exists():
            args.append(f"train.resume={run_dir}")
        run_dir.mkdir(parents=True, exist_ok=True)
        with open(run_dir / "train.log", "a") as log:
            proc = subprocess.run(
                [sys.executable, str(ROOT / "scripts" / "train.py"), *args],
                stdout=log,
                stderr=subprocess.STDOUT,
                cwd=ROOT,
            )
        if proc.returncode in STOPPED_BY:
            raise RuntimeError(
                f"training {run_dir} stopped by {STOPPED_BY[proc.returncode]}; the same "
                "command resumes it from its last checkpoint"
            )
        if proc.returncode != 0:
            raise RuntimeError(f"training {run_dir} failed (exit {proc.returncode}); see train.log")
    return _wall_time(run_dir)


def _wall_time(run_dir: Path) -> float:
    from gamfq_trl.training.episode_stats import read_episode_log

    rows = read_episode_log(run_dir)
    return float(rows[-1]["wall_time"]) if rows else float("nan")


def score_run(run_dir: Path, opponent: str, rounds: int) -> dict:
    """Face-off of the run's final policy against ``opponent`` (cached as JSON)."""
    out = run_dir / "faceoffs"
    path = out / f"vs_{opponent}.json"
    if not path.exists():
        out.mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, str(ROOT / "scripts" / "faceoff.py"), str(run_dir), opponent]
        cmd += ["--rounds", str(rounds), "--out", str(out), "--no-progress"]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        if proc.returncode != 0:
            raise RuntimeError(f"face-off {run_dir} vs {opponent} failed: {proc.stderr[-500:]}")
        written = sorted(out.glob(f"faceoff_*_vs_{opponent}.json"), key=lambda p: p.stat().st_mtime)
        written[-1].rename(path)
    return json.loads(path.read_text())


def summarise(
    study: str, runs: dict[str, list[Path]], opponents: list[str], out_dir: Path
) -> list[dict]:
    """One row per variant, pooled over seeds; written as CSV and markdown."""
    from gamfq_trl.evaluation.stats import wilson_interval

    rows = []
    for variant, dirs in runs.items():
        row: dict = {"variant": variant, "seeds": len(dirs)}
        row["overrides"] = " ".join(STUDIES[study][variant]) or "(base)"
        row["train_min"] = round(sum(_wall_time(d) for d in dirs) / len(dirs) / 60, 1)
        for opp in opponents:
            wins = n = 0
            acc = []
            per_seed = []
            for d in dirs:
                s = json.loads((d / "faceoffs" / f"vs_{opp}.json").read_text())["summary"]
                wins += s["wins"]  # draws count as non-wins, as in the face-off summary
                n += s["rounds"]
                per_seed.append(f"{s['win_rate']:.2f}")
                if "side1_attack_accuracy" in s:
                    acc.append(s["side1_attack_accuracy"])
            lo, hi = wilson_interval(wins, n)
            row[f"{opp}_win"] = round(wins / n, 3)
            row[f"{opp}_ci"] = f"{lo:.2f}-{hi:.2f}"
            row[f"{opp}_per_seed"] = "/".join(per_seed)
            if acc:
                row[f"{opp}_attack_acc"] = round(sum(acc) / len(acc), 3)
        rows.append(row)
    out_dir.mkdir(parents=True, exist_ok=True)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(out_dir / f"{study}.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(str(r.get(k, "")) for k in keys) + " |" for r in rows]
    (out_dir / f"{study}.md").write_text("\n".join(lines) + "\n")
    return rows


def main(argv: list[str] | None = None) -> int:
    """Train, score and tabulate; return the exit code."""
    args = parse_args(argv)
    if args.list:
        for name, variants in STUDIES.items():
            print(f"{name}: base {' '.join(STUDY_BASE[name])}")
            for v, o in variants.items():
                print(f"  {v}: {' '.join(o) or '(base)'}")
        return 0
    if args.study not in STUDIES:
        print(f"error: --study {args.study!r}; allowed: {', '.join(STUDIES)}", file=sys.stderr)
        return 2
    variants = STUDIES[args.study]
    chosen = [v for v in args.only.split(",") if v] or list(variants)
    bad = [v for v in chosen if v not in variants]
    if bad:
        print(f"error: unknown variant(s) {bad}; allowed: {', '.join(variants)}", file=sys.stderr)
        return 2
    opponents = [o for o in args.opponents.split(",") if o]
    root = Path(args.root or ROOT / "runs" / "ablate" / args.study)
    jobs = [(v, s) for v in chosen for s in args.seeds]
    runs: dict[str, list[Path]] = {v: [] for v in chosen}

    def one(job: tuple[str, int]) -> None:
        variant, seed = job
        run_dir = root / variant / f"s{seed}"
        overrides = [*STUDY_BASE[args.study], *args.extra, *variants[variant]]
        t0 = time.time()
        train_run(run_dir, overrides, seed)
        for opp in [] if args.train_only else opponents:
            score_run(run_dir, opp, args.rounds)
        runs[variant].append(run_dir)
        print(f"done {variant} seed {seed} ({time.time() - t0:.0f} s)", flush=True)

    try:
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            for fut in [pool.submit(one, j) for j in jobs]:
                fut.result()
    except RuntimeError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.train_only:
        return 0
    # the table pools every scored seed of a variant, also those of earlier invocations
    for v in runs:
        scored = [
            d
            for d in (root / v).glob("s*")
            if all((d / "faceoffs" / f"vs_{o}.json").exists() for o in opponents)
        ]
        runs[v] = sorted(set(runs[v]) | set(scored))
    rows = summarise(args.study, runs, opponents, Path(args.out))
    print((Path(args.out) / f"{args.study}.md").read_text())
    return 0 if rows else 1


if __name__ == "__main__":
    sys.exit(main())
