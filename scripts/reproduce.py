"""The reproduction study of issue 12, one command per experiment (docs/reproduction.md).

    python scripts/reproduce.py train --task battle --seeds 0 1 2 --chunk 1/3 --jobs 2
    python scripts/reproduce.py radius --task battle --seeds 0 1 --chunk 1/2
    python scripts/reproduce.py publish --task battle     # copy finished runs, play nothing
    python scripts/reproduce.py evaluate --task battle --rounds 200
    python scripts/reproduce.py evaluate --study radius --task battle --rounds 200

``train`` trains every (algorithm, seed) of a task at the default schedule, ``radius`` every
(algorithm, R, seed) of the radius ablation. Runs live in ``<root>/<study>/<task>/<variant>/
s<seed>`` (default root ``runs/reproduction``; variant ``gamfq`` or ``gamfq_r4``): a run with
``checkpoints/final.pt`` is skipped, one with only ``last.pt`` resumes (``train.resume``),
and one with neither whose copy under ``--out`` holds ``policy.pt`` (published from another
machine) is skipped too.
``--chunk i/n`` keeps the i-th of n contiguous slices of the full run list (seed-major, so
``--seeds 0 1 2 --chunk 1/3`` is seed 0 of every algorithm) and is the same on every rerun.
``--launcher local`` (default) trains through ``scripts/ablate.py``'s runner, ``--jobs`` at a
time; ``joblib``, ``submitit_local`` and ``slurm`` build Hydra multiruns of
``scripts/train.py -m hydra/launcher=<x>`` over the runs still to train. The plan (which
runs, which skipped) is printed first; ``--dry-run`` prints only that (and the commands).

``evaluate`` copies each finished run (the episode log gzipped as ``episodes.jsonl.gz``,
the Hydra config, and its networks as ``checkpoints/policy.pt``, which is committed: one
copy of the weights it plays with, ~2 MB) under ``<out>/<task>`` (radius:
``<out>/radius/<task>``), plays every run against the fixed opponents and a side-swapped
round-robin of all runs (cached per face-off, so a cut evaluation resumes), and writes
``summary.md``/``summary.json`` and the figures. Then ``python scripts/report.py
results/reproduction --faceoff-rounds 0`` builds the report from those files alone.
``evaluate --cached-only`` writes the same tables from the cached face-offs alone, for runs
whose checkpoints are gone (the pairs not played are listed); ``evaluate --play-missing``
first plays the uncached face-offs among the runs whose checkpoints are here or whose
``policy.pt`` was published (retrained runs must match their committed logs), so a study
can be finished with only the runs its missing pairs need.

``publish`` copies the finished runs (episode log, config, ``policy.pt``) under ``<out>``
and plays nothing: commit them at the end of a session, evaluate them in a later one.

``verify`` compares the episode logs of runs trained here with the copies committed under
``<out>`` (every field but ``wall_time``): training is bit-for-bit reproducible on one
CPU build, so a retrained run that matches its committed log has its original checkpoint
back, and the cached face-offs hold for it. Bad input fails with a one-line error and exit
code 2 before any work.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import shlex
import shutil
import subprocess
import sys
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from ablate import train_run  # noqa: E402  (the resumable runner of the ablations)

TASKS = ("battle", "battle_gathering", "predator_prey")
ALGOS = ("gamfq", "mfq", "mfac", "pomfq", "gamfq_random_gate")
RADIUS_TASKS = ("battle", "predator_prey")
RADIUS_ALGOS = ("gamfq", "mfq")
RADII = (2, 4, 6, 8)
LAUNCHERS = ("local", "joblib", "submitit_local", "slurm")
FIXED = ("scripted", "random", "chaser")
# the radius every group of a task has when env.radius is null (envs/tasks.py): a radius run
# at that R trains the main study's config, so it reuses the main run (predator-prey's
# default differs per group, 7 and 6, so no radius run equals it)
DEFAULT_RADIUS = {"battle": 6, "battle_gathering": 6}
# every run: no wandb, one torch thread, no in-training evaluation (the face-offs after
# training score the runs); ablate.train_run adds the same three
COMMON = ["logger=none", "train.threads=1", "train.eval_every=0"]


class InputError(ValueError):
    """Bad command-line input (reported as one line, exit code 2)."""


@dataclass(frozen=True)
class Run:
    """One training run of the study: ``study`` is ``main`` or ``radius``."""

    study: str
    task: str
    algo: str
    seed: int
    radius: int | None = None

    @property
    def variant(self) -> str:
        """The run's folder name above ``s<seed>``: the algorithm, ``_r<R>`` in the radius study."""
        return self.algo if self.radius is None else f"{self.algo}_r{self.radius}"

    def dir(self, root: Path) -> Path:
        """Where the run trains."""
        return root / self.study / self.task / self.variant / f"s{self.seed}"

    def overrides(self, extra: list[str]) -> list[str]:
        """The Hydra overrides of the run (without ``seed``)."""
        radius = [] if self.radius is None else [f"env.radius={self.radius}"]
        return [f"env={self.task}", f"algo={self.algo}", *radius, *extra]

    def copy_dir(self, out: Path) -> Path:
        """Where ``publish``/``evaluate`` put the run's copy under ``out`` (``--out``)."""
        return study_out(out, self.study, self.task) / "runs" / self.variant / f"s{self.seed}"

    def status(self, root: Path, out: Path | None = None) -> str:
        """``done`` (final.pt), ``resume`` (last.pt only), ``published`` (nothing here, but
        its copy under ``out`` holds the networks, ``policy.pt``: trained on another machine)
        or ``train`` (nothing yet)."""
        ckpt = self.dir(root) / "checkpoints"
        if (ckpt / "final.pt").is_file():
            return "done"
        if (ckpt / "last.pt").is_file():
            return "resume"
        if out is not None and (self.copy_dir(out) / POLICY).is_file():
            return "published"
        return "train"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints the usage too)
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _csv(text: str) -> list[str]:
    return [x for x in text.split(",") if x]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options (subcommands ``train``, ``radius``, ``evaluate``, ``publish``,
    ``verify``)."""
    p = _Parser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    for name in ("train", "radius"):
        s = sub.add_parser(
            name, help=f"train the {'radius ablation' if name == 'radius' else 'main study'}"
        )
        s.add_argument("--task", required=True)
        default_algos = RADIUS_ALGOS if name == "radius" else ALGOS
        s.add_argument("--algos", default=",".join(default_algos), help="comma-separated")
        s.add_argument(
            "--seeds", type=int, nargs="+", default=[0, 1] if name == "radius" else [0, 1, 2]
        )
        if name == "radius":
            s.add_argument("--radii", default=",".join(map(str, RADII)), help="comma-separated R")
        s.add_argument(
            "--episodes", type=int, default=None, help="train.episodes (default: the schedule's)"
        )
        s.add_argument("--chunk", default="1/1", help="i/n: the i-th of n slices of the run list")
        s.add_argument("--jobs", type=int, default=2, help="runs trained at once (default 2)")
        s.add_argument("--launcher", default="local", help=f"one of {', '.join(LAUNCHERS)}")
        s.add_argument("--root", default=str(ROOT / "runs" / "reproduction"))
        s.add_argument(
            "--out",
            default=str(ROOT / "results" / "reproduction"),
            help="the study's results: runs published there (policy.pt) are skipped",
        )
        s.add_argument("--extra", nargs="*", default=[], help="overrides added to every run")
        s.add_argument("--dry-run", action="store_true", help="print the plan only")
        s.add_argument(
            "--keep-last",
            action="store_true",
            help="keep last.pt (replay buffers, GBs) of finished runs, to extend them later",
        )
    e = sub.add_parser("evaluate", help="score the finished runs of a task")
    e.add_argument("--task", required=True)
    e.add_argument("--study", default="main", help="main | radius")
    e.add_argument("--algos", default="", help="comma-separated variants (default: all found)")
    e.add_argument("--rounds", type=int, default=200, help="round-robin rounds per pair")
    e.add_argument(
        "--fixed-rounds",
        type=int,
        default=None,
        help="rounds per fixed opponent (default --rounds)",
    )
    e.add_argument(
        "--opponents",
        default=None,
        help="fixed opponents (default scripted,random; radius: scripted)",
    )
    e.add_argument("--root", default=str(ROOT / "runs" / "reproduction"))
    e.add_argument("--out", default=str(ROOT / "results" / "reproduction"))
    e.add_argument("--num-envs", type=int, default=8)
    e.add_argument("--jobs", type=int, default=1, help="face-offs played at once (processes)")
    e.add_argument("--n-boot", type=int, default=200, help="bootstrap replicates")
    e.add_argument("--no-progress", action="store_true")
    e.add_argument("--dry-run", action="store_true", help="print the plan only")
    e.add_argument(
        "--cached-only",
        action="store_true",
        help="play nothing: write the tables from the face-offs already under --out (for runs "
        "whose checkpoints are gone; the pairs not played are listed)",
    )
    e.add_argument(
        "--play-missing",
        action="store_true",
        help="play the uncached face-offs among the runs whose checkpoints are under --root "
        "(each retrained run must match its committed episode log), then write the tables "
        "from every cached face-off, as --cached-only does",
    )
    for name, help_ in (
        (
            "publish",
            "copy the finished runs' logs, configs and networks under --out (plays nothing)",
        ),
        ("verify", "compare retrained runs' logs with the committed copies"),
    ):
        c = sub.add_parser(name, help=help_)
        c.add_argument("--task", required=True)
        c.add_argument("--study", default="main", help="main | radius")
        c.add_argument("--algos", default="", help="comma-separated variants (default: all found)")
        c.add_argument("--root", default=str(ROOT / "runs" / "reproduction"))
        c.add_argument("--out", default=str(ROOT / "results" / "reproduction"))
    return p.parse_args(argv)


def parse_chunk(text: str) -> tuple[int, int]:
    """``"i/n"`` -> ``(i, n)`` with ``1 <= i <= n``."""
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise InputError(f"--chunk {text!r}: expected i/n, e.g. 1/3") from None
    if not 1 <= i <= n:
        raise InputError(f"--chunk {text!r}: need 1 <= i <= n")
    return i, n


def take_chunk(runs: list[Run], i: int, n: int) -> list[Run]:
    """The i-th (1-based) of n contiguous, near-equal slices of ``runs``."""
    return runs[(i - 1) * len(runs) // n : i * len(runs) // n]


def known_algos() -> list[str]:
    """The algorithms with a config under ``conf/algo``."""
    return sorted(p.stem for p in (ROOT / "conf" / "algo").glob("*.yaml"))


def plan_runs(args: argparse.Namespace) -> list[Run]:
    """The full, ordered run list of a ``train``/``radius`` command (seed-major), checked."""
    study = "radius" if args.cmd == "radius" else "main"
    tasks = RADIUS_TASKS if study == "radius" else TASKS
    if args.task not in tasks:
        raise InputError(f"--task {args.task!r}; allowed: {', '.join(tasks)}")
    algos = _csv(args.algos)
    bad = [a for a in algos if a not in known_algos()]
    if bad or not algos:
        raise InputError(
            f"--algos {args.algos!r}: unknown {bad}; allowed: {', '.join(known_algos())}"
        )
    if len(set(args.seeds)) != len(args.seeds) or min(args.seeds) < 0:
        raise InputError(f"--seeds {args.seeds}: need distinct seeds >= 0")
    if args.launcher not in LAUNCHERS:
        raise InputError(f"--launcher {args.launcher!r}; allowed: {', '.join(LAUNCHERS)}")
    if args.jobs < 1:
        raise InputError(f"--jobs {args.jobs} must be >= 1")
    if args.episodes is not None and args.episodes < 1:
        raise InputError(f"--episodes {args.episodes} must be >= 1")
    radii: list[int | None] = [None]
    if study == "radius":
        try:
            radii = [int(r) for r in _csv(args.radii)]
        except ValueError:
            raise InputError(f"--radii {args.radii!r}: expected integers, e.g. 2,4,6,8") from None
        if not radii or min(radii) < 1:
            raise InputError(f"--radii {args.radii!r}: need radii >= 1")
    i, n = parse_chunk(args.chunk)
    runs = [Run(study, args.task, a, s, r) for s in args.seeds for r in radii for a in algos]
    return take_chunk(runs, i, n)


def run_extra(args: argparse.Namespace) -> list[str]:
    """The overrides every run of the command gets besides its own."""
    return [*([f"train.episodes={args.episodes}"] if args.episodes else []), *args.extra]


def check_overrides(runs: list[Run], extra: list[str]) -> None:
    """Compose each variant's config as ``scripts/train.py`` would; raise on the first bad one."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_train_script", ROOT / "scripts" / "train.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    for run in {r.variant: r for r in runs}.values():
        problem = script.precheck([*run.overrides(extra), *COMMON])
        if problem is not None:
            raise InputError(f"{run.variant}: {problem}")


def main_study_twin(run: Run) -> Run | None:
    """The main-study run with the same config as radius run ``run`` (R = the task's default
    for every group), or None."""
    if run.study != "radius" or run.radius != DEFAULT_RADIUS.get(run.task):
        return None
    return Run("main", run.task, run.algo, run.seed)


def link_main_study_twins(runs: list[Run], root: Path, dry_run: bool) -> None:
    """Point each radius run at the task's default R to its finished main-study twin (a
    relative symlink) instead of training the same config again."""
    for r in runs:
        twin = main_study_twin(r)
        if twin is None or r.dir(root).exists() or twin.status(root) != "done":
            continue
        print(f"  reuse {twin.dir(root)} as {r.variant} seed {r.seed} (same config)")
        if not dry_run:
            r.dir(root).parent.mkdir(parents=True, exist_ok=True)
            r.dir(root).symlink_to(os.path.relpath(twin.dir(root), r.dir(root).parent))


def print_plan(
    runs: list[Run], root: Path, header: str, out: Path | None = None
) -> dict[str, list[Run]]:
    """Print one line per run (done / published / resume / train) and return the runs by
    status; runs published under ``out`` are skipped like finished ones."""
    by: dict[str, list[Run]] = {"done": [], "published": [], "resume": [], "train": []}
    print(header)
    for r in runs:
        st = r.status(root, out)
        by[st].append(r)
        note = {
            "done": "skip (finished)",
            "published": "skip (published)",
            "resume": "resume",
            "train": "train",
        }[st]
        where = r.copy_dir(out) if st == "published" else r.dir(root)
        print(f"  {note:16s} {r.task} {r.variant} seed {r.seed}  {where}")
    published = f" + {len(by['published'])} published" if by["published"] else ""
    print(
        f"  {len(by['done'])} finished{published} (skipped), {len(by['resume'])} to resume, "
        f"{len(by['train'])} to train"
    )
    return by


def hydra_commands(
    runs: list[Run],
    root: Path,
    launcher: str,
    jobs: int,
    extra: list[str],
    out: Path | None = None,
) -> list[list[str]]:
    """Hydra multiruns (``scripts/train.py -m hydra/launcher=<x>``) that train ``runs``.

    Runs still to start are grouped into sweeps ``algo=a,b seed=0,1`` (same task, radius and
    seeds); each run to resume gets its own one-job sweep with ``train.resume``. Every job
    writes to ``Run.dir`` (``hydra.sweep.dir``/``subdir``). ``--jobs`` becomes joblib's
    ``n_jobs`` and SLURM's ``array_parallelism``; ``submitit_local`` (no such limit) gets
    sweeps of at most ``jobs`` runs. Runs published under ``out`` are left out.
    """
    seeds_of: dict[tuple, list[int]] = defaultdict(list)
    for r in runs:
        if r.status(root, out) == "train":
            seeds_of[(r.study, r.task, r.algo, r.radius)].append(r.seed)
    # (study, task, seeds) -> algo -> radii, then radii -> algos: a full algo x R x seed
    # product (the usual case) is one sweep
    radii_of: dict[tuple, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for (study, task, algo, radius), seeds in seeds_of.items():
        radii_of[(study, task, tuple(seeds))][algo].append(radius)
    sweeps = []
    for (study, task, seeds), per_algo in radii_of.items():
        algos_of: dict[tuple, list[str]] = defaultdict(list)
        for algo, radii in per_algo.items():
            algos_of[tuple(radii)].append(algo)
        for radii, algos in algos_of.items():
            if launcher == "submitit_local" and len(algos) * len(radii) * len(seeds) > jobs:
                for a in algos:
                    for r in radii:
                        for k in range(0, len(seeds), jobs):
                            sweeps.append((study, task, [r], [a], list(seeds[k : k + jobs]), None))
            else:
                sweeps.append((study, task, list(radii), algos, list(seeds), None))
    for r in runs:
        if r.status(root) == "resume":
            sweeps.append((r.study, r.task, [r.radius], [r.algo], [r.seed], r.dir(root)))
    cmds = []
    for study, task, radii, algos, seeds, resume in sweeps:
        plain = radii == [None]
        sub = "${algo.name}" + ("" if plain else "_r${env.radius}") + "/s${seed}"
        cmd = [sys.executable, str(ROOT / "scripts" / "train.py"), "-m"]
        cmd += [f"hydra/launcher={launcher}", f"env={task}", f"algo={','.join(algos)}"]
        cmd += [] if plain else [f"env.radius={','.join(map(str, radii))}"]
        cmd += [f"seed={','.join(map(str, seeds))}", *COMMON, *extra]
        cmd += [] if resume is None else [f"train.resume={resume}"]
        cmd += [f"hydra.sweep.dir={root / study / task}", f"hydra.sweep.subdir={sub}"]
        if launcher == "joblib":
            cmd.append(f"hydra.launcher.n_jobs={jobs}")
        elif launcher == "slurm":
            cmd.append(f"hydra.launcher.array_parallelism={jobs}")
        cmds.append(cmd)
    return cmds


def prune_finished(runs: list[Run], root: Path) -> None:
    """Delete ``last.pt`` of the finished runs (``final.pt`` written): it holds the replay
    buffers, 1-2.5 GB per run on these tasks, which 16 runs of a study cannot afford; nothing
    of the study reads it (``final.pt`` has the networks, the episode log the curves). Keep
    it with ``--keep-last`` to extend a run later with ``train.resume``."""
    for r in runs:
        last = r.dir(root) / "checkpoints" / "last.pt"
        if r.status(root) == "done" and last.is_file():
            size = last.stat().st_size
            last.unlink()
            print(f"  removed {last} ({size / 2**30:.1f} GiB; the run is finished)")


def _env() -> dict[str, str]:
    """The subprocess environment: this checkout first on PYTHONPATH (submitit jobs too)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    return env


def train_command(args: argparse.Namespace) -> int:
    """``train`` / ``radius``: print the plan, then train what is not finished."""
    runs = plan_runs(args)
    root = Path(args.root)
    extra = run_extra(args)
    check_overrides(runs, extra)
    link_main_study_twins(runs, root, args.dry_run)
    out = Path(args.out)
    by = print_plan(
        runs,
        root,
        f"plan: {runs[0].study if runs else args.cmd} study, "
        f"task {args.task}, chunk {args.chunk}: {len(runs)} runs",
        out,
    )
    todo = by["resume"] + by["train"]
    if args.launcher != "local":
        cmds = hydra_commands(runs, root, args.launcher, args.jobs, extra, out)
        for c in cmds:
            print("  $ " + shlex.join(["python", *c[1:]]))
    if args.dry_run or not todo:
        return 0
    failed: list[str] = []
    if args.launcher == "local":
        os.environ["PYTHONPATH"] = _env()["PYTHONPATH"]  # ablate.train_run's subprocess

        def one(r: Run) -> None:
            try:
                train_run(r.dir(root), r.overrides(extra), r.seed)
                print(f"done {r.variant} seed {r.seed}", flush=True)
            except RuntimeError as err:
                failed.append(str(err))

        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            list(pool.map(one, todo))
    else:
        for c in cmds:
            if subprocess.run(c, cwd=ROOT, env=_env()).returncode != 0:
                failed.append(f"exit != 0: {' '.join(c[1:])}")
    if not args.keep_last:
        prune_finished(runs, root)
    left = [r for r in runs if r.status(root, out) not in ("done", "published")]
    print(f"finished {len(runs) - len(left)}/{len(runs)} runs of this chunk")
    if len(left) < len(runs):  # checkpoints stay on this machine: keep the runs in git
        study = "radius" if args.cmd == "radius" else "main"
        print(
            f"keep them past this machine: python scripts/reproduce.py publish --task "
            f"{args.task} --study {study} --root {_rel(root)}, then commit results/"
        )
    for f in failed:
        print(f"not finished: {f}", file=sys.stderr)
    return 1 if failed or left else 0


# --------------------------------------------------------------------------- evaluate


def _rel(path: Path) -> Path:
    """``path`` relative to the working directory when inside it (portable face-off JSONs)."""
    try:
        return path.resolve().relative_to(Path.cwd().resolve())
    except ValueError:
        return path


def collect_finished(
    root: Path, study: str, task: str, only: list[str]
) -> tuple[list[Path], list[Path]]:
    """The finished and unfinished run dirs ``<root>/<study>/<task>/<variant>/s<seed>``."""
    base = root / study / task
    done, unfinished = [], []
    for d in sorted(base.glob("*/s*")) if base.is_dir() else []:
        if only and d.parent.name not in only:
            continue
        if (d / "checkpoints" / "final.pt").is_file():
            done.append(d)
        elif (d / "checkpoints").is_dir():
            unfinished.append(d)
    return done, unfinished


def compare_with_copy(here: Path, copy: Path) -> tuple[int, int, str | None]:
    """The run trained at ``here`` against its evaluated copy ``copy``: the identical
    episodes, the copy's episode count and the first difference (``None``: none), by
    :func:`compare_episode_logs`. Shared by ``verify`` and :func:`check_retrained`."""
    from gamfq_trl.training.episode_stats import read_episode_log

    committed = read_episode_log(copy)
    same, diff = compare_episode_logs(read_episode_log(here), committed)
    return same, len(committed), diff


def check_retrained(out: Path, done: list[Path]) -> None:
    """``evaluate --play-missing`` mixes new face-offs with cached ones, so each run of
    ``done`` that ``out`` already holds a copy of must be the same training: its episode log
    equal to the copy's (all fields but the wall time; ``verify`` prints the same check)."""
    for d in done:
        copy = out / "runs" / d.parent.name / d.name
        if not copy.is_dir():
            continue
        same, _, diff = compare_with_copy(d, copy)
        if diff is not None:
            raise InputError(
                f"{d}: not the run evaluated before under {copy} (after {same} identical "
                f"episodes, {diff}); --play-missing would mix two trainings' face-offs"
            )


def evaluated_elsewhere(out: Path, done: list[Path]) -> list[str]:
    """The runs ``<variant>/s<seed>`` that an earlier evaluation copied under ``out/runs`` but
    that are neither among ``done`` nor hold their networks there (``policy.pt``, or the
    ``final.pt`` of older copies): copies made before the policies were published have only
    their episode logs and face-offs on a new machine, and a new round-robin without them
    would replace their results."""
    here = {(d.parent.name, d.name) for d in done}
    gone = []
    for d in sorted((out / "runs").glob("*/s*")) if (out / "runs").is_dir() else []:
        networks = (d / POLICY).is_file() or (d / "checkpoints" / "final.pt").is_file()
        if (d.parent.name, d.name) in here or networks:
            continue
        gone.append(f"{d.parent.name}/{d.name}")
    return gone


def _gzip_copy(src: Path, dst: Path) -> None:
    """``src`` gzip-compressed into ``dst`` with the same bytes for the same input (no name
    or time in the header), written atomically; ``dst`` gets ``src``'s modification time,
    as ``shutil.copy2`` gives, for the up-to-date check of :func:`copy_run`."""
    tmp = dst.with_name(dst.name + ".tmp")
    with (
        open(src, "rb") as f,
        open(tmp, "wb") as raw,
        gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0) as gz,
    ):
        shutil.copyfileobj(f, gz)
    st = src.stat()
    os.utime(tmp, ns=(st.st_atime_ns, st.st_mtime_ns))
    tmp.replace(dst)


def copy_run(src: Path, dst: Path, keep_committed: bool = False) -> Path:
    """Copy what the report needs of a finished run (the episode log as
    ``episodes.jsonl.gz``, the Hydra config; :func:`publish_policy` adds the networks);
    files already copied and not older than their source are kept. A plain
    ``episodes.jsonl`` left in ``dst`` by an older copy is removed (the readers would prefer
    it to the ``.gz``). ``keep_committed``: keep an existing log and config copy whatever
    their age (a retrained run checked equal to it by :func:`check_retrained` differs only in
    its wall times, and in its config's ``train.resume`` path when it was resumed; the copies
    are the original's)."""
    for rel, out in (
        ("episodes.jsonl", "episodes.jsonl.gz"),
        (".hydra/config.yaml", ".hydra/config.yaml"),
    ):
        s, d = src / rel, dst / out
        if keep_committed and d.is_file():
            continue
        if s.is_file() and (not d.is_file() or d.stat().st_mtime < s.stat().st_mtime):
            d.parent.mkdir(parents=True, exist_ok=True)
            if out.endswith(".gz"):
                _gzip_copy(s, d)
            else:
                shutil.copy2(s, d)
    if (dst / "episodes.jsonl.gz").is_file():
        (dst / "episodes.jsonl").unlink(missing_ok=True)
    return dst


POLICY = Path("checkpoints") / "policy.pt"
"""Where a run copy keeps its networks (:func:`publish_policy`); committed with the results."""


def publish_policy(src: Path, dst: Path, keep_committed: bool = False) -> Path:
    """Write ``dst/checkpoints/policy.pt``, the networks the finished run ``src`` plays with
    (``gamfq_trl.evaluation.runs.save_policy``: one copy of the weights, no optimizer or
    replay state; ~2 MB on the battle tasks), unless one exists that is not older than
    ``src``'s ``final.pt``. Committed with the results, it lets a later machine play the
    study's missing face-offs without retraining the run. ``keep_committed``: keep an
    existing one (a retrained run checked equal plays the same). Returns its path."""
    from gamfq_trl.evaluation.runs import load_run, save_policy

    final, policy = src / "checkpoints" / "final.pt", dst / POLICY
    if policy.is_file() and (keep_committed or policy.stat().st_mtime >= final.stat().st_mtime):
        return policy
    return save_policy(load_run(src), policy)


def published_runs(out: Path, done: list[Path], only: list[str]) -> list[Path]:
    """The run copies under ``out/runs`` with a published ``policy.pt`` whose runs are not
    among ``done`` (trained elsewhere): they play from that file."""
    here = {(d.parent.name, d.name) for d in done}
    return [
        c
        for c in run_copies(out, only)
        if (c.parent.name, c.name) not in here and (c / POLICY).is_file()
    ]


def _pooled(matches: list[Any], key) -> dict[tuple[str, str], dict[str, int]]:
    """Wins/draws/rounds of ``key(side1)`` against ``key(side2)`` summed over matches."""
    out: dict[tuple[str, str], dict[str, int]] = defaultdict(
        lambda: {"wins": 0, "draws": 0, "n": 0, "losses": 0}
    )
    for m in matches:
        s = m.summary()
        a, b = key(m, 1), key(m, 2)
        if a == b:
            continue
        for (x, y), w, lo in (((a, b), s["wins"], s["losses"]), ((b, a), s["losses"], s["wins"])):
            row = out[(x, y)]
            row["wins"] += w
            row["losses"] += lo
            row["draws"] += s["draws"]
            row["n"] += s["rounds"]
    return dict(out)


def _radius_point(variant: str, mean: float, low: float, high: float) -> dict:
    """One point of the radius figure from a ``<algo>_r<R>`` variant name."""
    label, radius = variant.rsplit("_r", 1)
    return {"label": label, "radius": int(radius), "mean": mean, "low": low, "high": high}


def _predator_prey_roles(
    out: Path, study: str, fixed: dict[str, list[Any]], tournament: Any
) -> tuple[list[dict[str, Any]], list[Path]]:
    """Predator-prey by role: ``pp_roles.md``/``.json`` from the round-robin, the rows of
    the runs against the fixed opponents, and (radius study) steps against R per role."""
    from gamfq_trl.evaluation.plots import plot_radius_ablation
    from gamfq_trl.evaluation.roles import fixed_role_rows, role_table, roles_markdown

    table = role_table(tournament.matches)
    (out / "pp_roles.json").write_text(json.dumps(table, indent=1) + "\n")
    (out / "pp_roles.md").write_text(roles_markdown(table))
    rows = fixed_role_rows(fixed)
    figs = []
    if study == "radius":
        for opp in fixed:
            for role, what in (
                ("predator", f"steps our predators take to clear {opp}'s prey"),
                ("prey", f"steps our prey hold out against {opp}'s predators"),
            ):
                pts = [
                    _radius_point(r["variant"], **r["length"])
                    for r in rows
                    if r["opponent"] == opp and r["role"] == role
                ]
                figs.append(
                    plot_radius_ablation(
                        pts,
                        out / f"radius_{role}_steps_vs_{opp}.png",
                        metric=what,
                        title="predator_prey: radius ablation (95% over rounds)",
                    )
                )
    return rows, figs


def write_summary(
    out: Path,
    task: str,
    study: str,
    fixed: dict[str, list[Any]],
    tournament: Any,
    missing: list[str] | None = None,
) -> Path:
    """``summary.md`` / ``summary.json`` and the figures of one evaluated task; ``missing``
    names the face-offs not played (``evaluate --cached-only``), stated at the top."""
    from gamfq_trl.evaluation.plots import plot_faceoff_bars, plot_radius_ablation
    from gamfq_trl.evaluation.roles import fixed_roles_markdown
    from gamfq_trl.evaluation.stats import seed_interval, wilson_interval

    variant = lambda m, side: (m.side1 if side == 1 else m.side2).split("/s")[0]  # noqa: E731
    rows = []
    for opp, matches in fixed.items():
        per: dict[str, list[Any]] = defaultdict(list)
        for m in matches:
            per[variant(m, 1)].append(m.summary())
        for v, ss in sorted(per.items()):
            w, n = sum(s["wins"] for s in ss), sum(s["rounds"] for s in ss)
            lo, hi = wilson_interval(w, n)
            over_seeds = seed_interval([s["win_rate"] for s in ss], low=0.0, high=1.0)
            rows.append(
                {
                    "variant": v,
                    "opponent": opp,
                    "seeds": len(ss),
                    "wins": w,
                    "n": n,
                    "draws": sum(s["draws"] for s in ss),
                    "win_rate": w / n if n else None,
                    "low": lo,
                    "high": hi,
                    "per_seed": [s["win_rate"] for s in ss],
                    "seed_mean": over_seeds["mean"],
                    "seed_low": over_seeds["low"],
                    "seed_high": over_seeds["high"],
                }
            )
    heads = _pooled(tournament.matches, variant)
    lines = [
        f"# Reproduction study: {task} ({study})",
        "",
        "Generated by `scripts/reproduce.py evaluate`; see docs/reproduction.md.",
        "",
        *(
            [
                f"**Incomplete**: {len(missing)} face-off(s) not played (their checkpoints "
                "were gone; tables from the cached ones): " + ", ".join(missing) + ".",
                "",
            ]
            if missing
            else []
        ),
        "## Against the fixed opponents",
        "",
        "Win rate with rounds pooled over seeds (Wilson 95%: round-to-round noise only), and",
        "the mean of the per-seed win rates with a 95% t interval over training seeds (how far",
        "the mean would move with other seeds; none with one seed).",
        "",
        "| variant | opponent | seeds | W-D-L | win rate, pooled (Wilson 95%) | mean over seeds"
        " (95% over seeds) | per seed |",
        "|---|---|---:|---|---|---|---|",
    ]
    for r in rows:
        over = (
            f"{r['seed_mean']:.2f} ({r['seed_low']:.2f}-{r['seed_high']:.2f})"
            if r["seed_low"] is not None
            else f"{r['seed_mean']:.2f}"
        )
        lines.append(
            f"| {r['variant']} | {r['opponent']} | {r['seeds']} | {r['wins']}-{r['draws']}-"
            f"{r['n'] - r['wins'] - r['draws']} | {r['win_rate']:.2f} ({r['low']:.2f}-"
            f"{r['high']:.2f}) | {over} | {' / '.join(f'{x:.2f}' for x in r['per_seed'])} |"
        )
    lines += [
        "",
        "## Head to head (round-robin, pooled over seed pairs, Wilson 95%)",
        "",
        "| variant | against | rounds | W-D-L | win rate (95% CI) |",
        "|---|---|---:|---|---|",
    ]
    for (a, b), h in sorted(heads.items()):
        lo, hi = wilson_interval(h["wins"], h["n"])
        lines.append(
            f"| {a} | {b} | {h['n']} | {h['wins']}-{h['draws']}-{h['losses']} | "
            f"{h['wins'] / h['n']:.2f} ({lo:.2f}-{hi:.2f}) |"
        )
    bars = [{"label": f"{a} v {b}", **h} for (a, b), h in sorted(heads.items()) if a < b]
    bars += [
        {
            "label": f"{r['variant']} v {r['opponent']}",
            "wins": r["wins"],
            "n": r["n"],
            "draws": r["draws"],
        }
        for r in rows
    ]
    figs = [
        plot_faceoff_bars(
            bars, out / "faceoff_bars.png", title=f"{task}: face-offs pooled over seeds"
        )
    ]
    role_rows: list[dict[str, Any]] = []
    if task == "predator_prey":
        role_rows, role_figs = _predator_prey_roles(out, study, fixed, tournament)
        figs += role_figs
        lines += [
            "",
            "## Predator-prey by role against the fixed opponents",
            "",
            "Win or loss says nothing here (every side-swapped pair ends 0.5 under the",
            "fraction rule); what separates runs is how fast their predators clear the fixed",
            "team's prey (fewer steps is better) and how long their prey hold out against the",
            "fixed team's predators (more is better). Steps until the last prey is caught, or",
            "the episode limit. Round-robin by role: `pp_roles.md`.",
            "",
            fixed_roles_markdown(role_rows),
        ]
    if study == "radius":
        # win rates against a fixed team are 0.5 by construction on predator-prey (above)
        for opp in fixed if task != "predator_prey" else ():
            pts = [
                _radius_point(r["variant"], r["win_rate"], r["low"], r["high"])
                for r in rows
                if r["opponent"] == opp
            ]
            figs.append(
                plot_radius_ablation(
                    pts,
                    out / f"radius_vs_{opp}.png",
                    metric=f"win rate vs {opp}",
                    title=f"{task}: radius ablation (Wilson 95%)",
                )
            )
        elo = [
            _radius_point(r["name"], r["rating"], r["low"], r["high"])
            for r in tournament.ratings.get("algo_seeds", [])
            if "_r" in r["name"]
        ]
        if elo:
            figs.append(
                plot_radius_ablation(
                    elo,
                    out / "radius_elo.png",
                    metric="Bradley-Terry Elo",
                    title=f"{task}: radius ablation, round-robin (bootstrap over seeds)",
                )
            )
    lines += (
        [""]
        + [f"![{p.stem}]({p.name})" for p in figs]
        + ["", "Round-robin tables: `round_robin.md`.", ""]
    )
    (out / "summary.json").write_text(
        json.dumps(
            {
                "task": task,
                "study": study,
                "not_played": list(missing or []),
                "fixed": rows,
                "fixed_by_role": role_rows,
                "head_to_head": [
                    {"variant": a, "against": b, **h} for (a, b), h in sorted(heads.items())
                ],
            },
            indent=1,
        )
    )
    md = out / "summary.md"
    md.write_text("\n".join(lines))
    return md


def _cached_rounds(path: Path) -> int | None:
    """Rounds of the face-off cached at ``path`` (None when there is none or it is unreadable)."""
    try:
        return int(json.loads(path.read_text())["rounds"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def fixed_path(out: Path, label: str, opponent: str) -> Path:
    """Where ``evaluate`` caches run ``label``'s face-off against a fixed opponent."""
    return out / "vs_fixed" / f"faceoff_{label.replace('/', '_')}_vs_{opponent}.json"


def run_copies(out: Path, only: list[str]) -> list[Path]:
    """The run copies ``<out>/runs/<variant>/s<seed>`` (of the ``only`` variants, if given)."""
    runs = out / "runs"
    found = sorted(runs.glob("*/s*")) if runs.is_dir() else []
    return [d for d in found if not only or d.parent.name in only]


def study_out(out: Path, study: str, task: str) -> Path:
    """The results folder of one study's task under ``out``: ``out/<task>`` for the main
    study, ``out/radius/<task>`` for the radius ablation."""
    return out / task if study == "main" else out / "radius" / task


def task_out(args: argparse.Namespace) -> Path:
    """The results folder of ``--study``/``--task`` under ``--out``, both checked."""
    if args.study not in ("main", "radius"):
        raise InputError(f"--study {args.study!r}; allowed: main, radius")
    tasks = RADIUS_TASKS if args.study == "radius" else TASKS
    if args.task not in tasks:
        raise InputError(f"--task {args.task!r}; allowed: {', '.join(tasks)}")
    return study_out(Path(args.out), args.study, args.task)


def evaluate_command(args: argparse.Namespace) -> int:
    """``evaluate``: copy, face the fixed opponents, round-robin, summarise one task."""
    out = task_out(args)
    fixed_rounds = args.rounds if args.fixed_rounds is None else args.fixed_rounds
    if args.rounds < 1 or fixed_rounds < 0 or args.num_envs < 1 or args.jobs < 1:
        raise InputError("--rounds, --num-envs and --jobs must be >= 1, --fixed-rounds >= 0")
    default_opps = "scripted" if args.study == "radius" else "scripted,random"
    opponents = _csv(args.opponents if args.opponents is not None else default_opps)
    bad = [o for o in opponents if o not in FIXED]
    if bad:
        raise InputError(f"--opponents: unknown {bad}; allowed: {', '.join(FIXED)}")
    if args.cached_only and args.play_missing:
        raise InputError("--cached-only plays nothing and --play-missing plays: give one")
    if args.cached_only:
        return summarise_cached(args, out, opponents, fixed_rounds)
    root = Path(args.root)
    done, unfinished = collect_finished(root, args.study, args.task, _csv(args.algos))
    published = published_runs(out, done, _csv(args.algos))
    if len(done) + len(published) < 2:
        raise InputError(
            f"{root / args.study / args.task}: {len(done)} finished runs and {len(published)} "
            f"published under {out / 'runs'} (checkpoints/policy.pt), need >= 2"
        )
    missing = evaluated_elsewhere(out, done)
    if missing and not args.play_missing:
        raise InputError(
            f"{out} holds {len(missing)} evaluated run(s) whose checkpoints are not under "
            f"{root / args.study / args.task} (e.g. {missing[0]}): evaluating the {len(done)} "
            "here would overwrite their tables; put their checkpoints back (final.pt), give "
            "another --out, play only the missing face-offs of the runs here (--play-missing) "
            "or rebuild the tables from the cached face-offs (--cached-only)"
        )
    if args.play_missing:
        check_retrained(out, done)
    print(
        f"plan: evaluate {args.study} {args.task}: {len(done)} finished runs here, "
        f"{len(published)} more published from elsewhere -> {out}"
    )
    for d in done:
        print(f"  run  {d.parent.name} {d.name}")
    for d in published:
        print(f"  run  {d.parent.name} {d.name} (trained elsewhere: its {POLICY})")
    for d in unfinished:
        print(f"  left out (not finished) {d.parent.name} {d.name}")
    from gamfq_trl.evaluation.tournament import pair_cache_name

    # one order for the runs here and the published ones: a cached pair's file names its
    # sides in this order (sorted labels, as the sorted run folders always gave)
    entries_dirs = sorted([*done, *published], key=lambda d: f"{d.parent.name}/{d.name}")
    n_pairs = len(entries_dirs) * (len(entries_dirs) - 1) // 2
    labels = [f"{d.parent.name}/{d.name}" for d in entries_dirs]
    pairs_done = sum(
        _cached_rounds(out / "faceoffs" / pair_cache_name(a, b)) == args.rounds
        for i, a in enumerate(labels)
        for b in labels[i + 1 :]
    )
    fixed_done = sum(
        _cached_rounds(fixed_path(out, a, o)) == fixed_rounds for a in labels for o in opponents
    )
    print(
        f"  {n_pairs} round-robin pairs x {args.rounds} rounds ({pairs_done} cached), "
        f"{len(labels) * len(opponents)} fixed face-offs x {fixed_rounds} rounds "
        f"({fixed_done} cached)"
    )
    if args.dry_run:
        return 0
    import torch

    from gamfq_trl.evaluation.faceoff import faceoff, load_faceoff_json
    from gamfq_trl.evaluation.runs import load_run
    from gamfq_trl.evaluation.tournament import (
        play_in_processes,
        play_round_robin,
        round_robin,
    )

    torch.set_num_threads(1)
    sides = []
    here = set(done)
    for d in entries_dirs:
        copy = d
        if d in here:
            copy = out / "runs" / d.parent.name / d.name
            copy_run(d, copy, keep_committed=args.play_missing)
            publish_policy(d, copy, keep_committed=args.play_missing)
        side = load_run(_rel(copy / POLICY))
        side.label = f"{d.parent.name}/{d.name}"
        # Bradley-Terry per variant, bootstrapped over seeds: the algorithm in the main study
        # (or an extra variant folder such as ``gamfq_paper_gate``), (algorithm, R) in radius
        side.algo = d.parent.name
        sides.append(side)
    fixed: dict[str, list[Any]] = {o: [] for o in opponents if fixed_rounds > 0}
    entries: list[Any] = [*sides, *fixed]  # runs, then the fixed opponents by name
    path_of = {
        (i, len(sides) + k): fixed_path(out, s.label, o)
        for k, o in enumerate(fixed)
        for i, s in enumerate(sides)
    }
    results: dict[tuple[int, int], Any] = {}
    for pair, path in path_of.items():
        res = load_faceoff_json(path) if path.is_file() else None
        if res is not None and res.rounds == fixed_rounds:
            results[pair] = res
    todo = [p for p in path_of if p not in results]
    opts = dict(rounds=fixed_rounds, num_envs=args.num_envs, progress=False)
    played = (
        play_in_processes(entries, todo, opts, args.jobs)
        if args.jobs > 1
        else (((i, j), faceoff(entries[i], entries[j], **opts)) for i, j in todo)
    )
    for pair, res in played:
        res.to_json(path_of[pair])
        results[pair] = res
    for i, j in path_of:
        res = results[(i, j)]
        fixed[entries[j]].append(res)
        print(f"  {entries[i].label} vs {entries[j]}: {res.summary()['win_rate']:.2f}", flush=True)
    rr_opts = dict(
        rounds=args.rounds,
        num_envs=args.num_envs,
        progress=not args.no_progress,
        save_dir=out / "faceoffs",
        jobs=args.jobs,
    )
    if args.play_missing:  # play what the cache lacks, then rate every run evaluated here
        play_round_robin(sides, **rr_opts)
        return summarise_cached(args, out, opponents, fixed_rounds)
    t = round_robin(sides, n_boot=args.n_boot, **rr_opts)
    md, _ = t.write(out, match_dir=out / "faceoffs")
    summary = write_summary(out, args.task, args.study, fixed, t)
    print(f"wrote {md} and {summary}")
    return 0


def summarise_cached(
    args: argparse.Namespace, out: Path, opponents: list[str], fixed_rounds: int
) -> int:
    """``evaluate --cached-only``: the tables and figures of ``out`` from its cached
    face-offs alone (no checkpoint is loaded, nothing is played). The entries are the run
    copies under ``out/runs``; pairs and fixed face-offs without a cached JSON of the asked
    rounds are left out and listed, in the output and in ``summary.md``."""
    from gamfq_trl.evaluation.faceoff import load_faceoff_json
    from gamfq_trl.evaluation.tournament import _cached_match, tournament_from_matches

    labels = [f"{d.parent.name}/{d.name}" for d in run_copies(out, _csv(args.algos))]
    if len(labels) < 2:
        raise InputError(f"{out / 'runs'}: {len(labels)} evaluated runs, need >= 2")
    fixed: dict[str, list[Any]] = {o: [] for o in opponents if fixed_rounds > 0}
    missing = []
    for o in fixed:
        for a in labels:
            path = fixed_path(out, a, o)
            m = load_faceoff_json(path) if path.is_file() else None
            if m is not None and m.rounds == fixed_rounds:
                fixed[o].append(m)
            else:
                missing.append(f"{a} v {o}")
    matches = []
    for i, a in enumerate(labels):
        for b in labels[i + 1 :]:
            m = _cached_match(out / "faceoffs", a, b, args.rounds)
            if m is not None:
                matches.append(m)
            else:
                missing.append(f"{a} v {b}")
    if not matches:
        raise InputError(f"{out / 'faceoffs'}: no cached pair of {args.rounds} rounds")
    n_pairs = len(labels) * (len(labels) - 1) // 2
    print(
        f"plan: summarise {args.study} {args.task} from cache: {len(labels)} runs, "
        f"{len(matches)} of {n_pairs} pairs, "
        f"{sum(map(len, fixed.values()))} of {len(labels) * len(fixed)} fixed face-offs"
    )
    for name in missing:
        print(f"  not played: {name}")
    if args.dry_run:
        return 0
    t = tournament_from_matches(
        matches,
        entries=labels,
        algos={a: a.split("/s")[0] for a in labels},
        task=matches[0].task,
        rule=matches[0].rule,
        n_boot=args.n_boot,
    )
    md, _ = t.write(out, match_dir=out / "faceoffs")
    summary = write_summary(out, args.task, args.study, fixed, t, missing=missing)
    print(f"wrote {md} and {summary}")
    return 0


# fields of an episode record that depend on the machine's speed, not on what was learned
TIMING_FIELDS = ("wall_time",)


def compare_episode_logs(
    new: list[dict[str, Any]], committed: list[dict[str, Any]]
) -> tuple[int, str | None]:
    """How many of ``new``'s episodes equal ``committed``'s (all fields but
    :data:`TIMING_FIELDS`), and the first difference as text (``None`` when there is none).
    ``new`` may be a prefix (a run still training); episodes past ``committed``'s end differ."""
    for i, rec in enumerate(new):
        if i >= len(committed):
            return i, f"episode {rec['episode']}: not in the committed log ({len(committed)})"
        old = committed[i]
        for key in sorted(set(rec) | set(old)):
            if key not in TIMING_FIELDS and rec.get(key) != old.get(key):
                return i, (
                    f"episode {rec['episode']}: {key} = {rec.get(key)!r}, "
                    f"committed {old.get(key)!r}"
                )
    return len(new), None


def publish_command(args: argparse.Namespace) -> int:
    """``publish``: copy every finished run of ``--task`` (episode log, config) under
    ``--out`` with its networks (``policy.pt``), playing nothing, so that runs finished at the
    end of a session can be committed before their machine goes; ``evaluate`` plays them
    later, on any machine. A run whose copy is already there must be the same training (its
    log equal to the copy's); the copy is then kept as it is."""
    out = task_out(args)
    base = Path(args.root) / args.study / args.task
    done, unfinished = collect_finished(Path(args.root), args.study, args.task, _csv(args.algos))
    if not done:
        raise InputError(f"{base}: no finished runs (checkpoints/final.pt) to publish")
    check_retrained(out, done)
    import torch

    torch.set_num_threads(1)
    for d in done:
        copy = out / "runs" / d.parent.name / d.name
        copy_run(d, copy, keep_committed=True)
        policy = publish_policy(d, copy, keep_committed=True)
        mb = policy.stat().st_size / 1e6
        print(f"  published {d.parent.name}/{d.name} -> {_rel(copy)} (policy.pt {mb:.1f} MB)")
    for d in unfinished:
        print(f"  left out (not finished) {d.parent.name}/{d.name}")
    print(f"commit {_rel(out / 'runs')}; `evaluate --task {args.task} --play-missing` plays them")
    return 0


def verify_command(args: argparse.Namespace) -> int:
    """``verify``: exit 0 when every run trained here matches its committed log, else 1."""
    out = task_out(args)
    copies = run_copies(out, _csv(args.algos))
    if not copies:
        raise InputError(f"{out / 'runs'}: no committed run copies to compare with")
    base = Path(args.root) / args.study / args.task
    bad = compared = 0
    for copy in copies:
        here = base / copy.parent.name / copy.name
        name = f"{copy.parent.name}/{copy.name}"
        if not (here / "episodes.jsonl").is_file():
            print(f"  {name}: not trained here ({here})")
            continue
        same, n_committed, diff = compare_with_copy(here, copy)
        compared += 1
        if diff is None:
            print(f"  {name}: identical over {same} of {n_committed} episodes")
        else:
            bad += 1
            print(f"  {name}: differs after {same} identical episodes ({diff})")
    if not compared:
        print(f"nothing to compare: no run of {out / 'runs'} is trained under {base}")
    return 1 if bad or not compared else 0


def main(argv: list[str] | None = None) -> int:
    """Dispatch the subcommand; return the exit code."""
    args = parse_args(argv)
    try:
        if args.cmd == "evaluate":
            return evaluate_command(args)
        if args.cmd == "verify":
            return verify_command(args)
        if args.cmd == "publish":
            return publish_command(args)
        return train_command(args)
    except (InputError, ValueError, FileNotFoundError) as err:  # RunError is a ValueError
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
