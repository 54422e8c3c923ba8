"""Predator-prey in two phases, with no scripted team in training (docs/learning.md,
"Against the finished lineages of their own run").

    python scripts/pp_two_phase.py --root runs/pp_two_phase --seed 0 --jobs 2
    python scripts/pp_compare.py runs/pp_two_phase/team_s0 --opponent scripted --rounds 1000 --horizon 10

1. ``phase1_s<seed>``: self-play, ``--lineages`` lineages per group trained together
   (``train.population``) with the groups taking turns of ``--turn`` episodes to learn
   (``train.alternate_every``), ``--phase1-episodes`` episodes.
2. ``prey_s<seed>`` and ``predator_s<seed>``: each group trained from scratch against the
   other group's finished phase-1 lineages, played greedily as a fixed mix
   (``train.fixed_opponents``), ``--phase2-episodes`` episodes each; with ``--jobs 2`` the
   two train at once.
3. ``team_s<seed>``: the phase-2 predators and prey as one run (``scripts/compose_team.py``),
   for face-offs and ``pp_compare.py``.

This is what ``bash scripts/run.sh env=predator_prey`` trains (``scripts/default_run.py``).
Measured on this 2-core CPU (seeds 0-2, the defaults below, 1000 rounds on fresh worlds,
``pp_compare.py TEAM --opponent scripted --rounds 1000 --horizon 10 --seed 2``): the
composed teams' prey keep 0.101 / 0.095 / 0.096 alive at 10 steps against the ``scripted``
predators (the ``scripted`` prey 0.077), their predators catch 0.992 / 0.991 / 0.991 of the
``scripted`` prey within 10 steps (the ``scripted`` predators 0.923); 95% intervals apart in
all (on a second set, ``--seed 3``, seed 1's prey touch: 0.091 against 0.080). Phase 1
takes about an hour here, each phase-2 run 17-50 min.

Every run resumes: run the same command again after an interruption (phase 1 keeps no replay
buffer in ``last.pt``, ~7 GB with three lineages, so its resume is not exact; the phase-2
runs' is). Hydra overrides after ``--`` go to every run (they win over the script's).
``--dry-run`` prints the commands. Bad input fails with a one-line error and exit code 2.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from ablate import train_arguments, train_run  # noqa: E402  (the ablations' resumable runner)

from gamfq_trl.evaluation.opponents import TASK_GROUPS  # noqa: E402
from gamfq_trl.training.population import lineage_name  # noqa: E402

GROUPS = TASK_GROUPS["predator_prey"]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--root", default="runs/pp_two_phase", help="where the runs go")
    p.add_argument("--seed", type=int, default=None, help="default 0; or seed=N after --")
    p.add_argument("--lineages", type=int, default=3, help="phase 1: train.population")
    p.add_argument("--turn", type=int, default=300, help="phase 1: train.alternate_every")
    p.add_argument("--phase1-episodes", type=int, default=9000)
    p.add_argument("--phase2-episodes", type=int, default=9000)
    p.add_argument("--jobs", type=int, default=1, help="phase-2 runs trained at once (1 or 2)")
    p.add_argument("--dry-run", action="store_true", help="print the commands, train nothing")
    p.add_argument("overrides", nargs="*", help="Hydra overrides for every run (after --)")
    args = p.parse_args(argv)
    args.overrides = _own_overrides(p, args)
    for name in ("lineages", "turn", "phase1_episodes", "phase2_episodes"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')}={getattr(args, name)} must be >= 1")
    if args.lineages < 2:
        p.error(f"--lineages={args.lineages} must be >= 2 (phase 2 plays a mix of lineages)")
    if args.jobs not in (1, 2):
        p.error(f"--jobs={args.jobs} must be 1 or 2 (there are two phase-2 runs)")
    return args


def _own_overrides(p: argparse.ArgumentParser, args: argparse.Namespace) -> list[str]:
    """The overrides passed on to every run: ``seed=N`` becomes ``--seed``, ``env=predator_prey``
    is implied (so ``scripts/run.sh env=predator_prey ...`` can hand its arguments over), and
    what the recipe sets itself (another task, the run directories) is refused."""
    kept = []
    for override in args.overrides:
        key, _, value = override.partition("=")
        if key == "seed":
            if not value.lstrip("-").isdigit():
                p.error(f"{override}: the seed must be an integer")
            if args.seed is not None and args.seed != int(value):
                p.error(f"{override} contradicts --seed {args.seed}")
            args.seed = int(value)
        elif key == "env":
            if value != "predator_prey":
                p.error(f"{override}: this recipe trains predator_prey only")
        elif key.startswith(("hydra.", "train.resume")):
            p.error(f"{override}: the recipe places and resumes its runs itself (use --root)")
        else:
            kept.append(override)
    if args.seed is None:
        args.seed = 0
    return kept


def phase1_overrides(args: argparse.Namespace) -> list[str]:
    """Phase 1: a self-play population taking turns."""
    return [
        "env=predator_prey",
        f"train.population={args.lineages}",
        f"train.alternate_every={args.turn}",
        f"train.episodes={args.phase1_episodes}",
        f"train.exploration_episodes={30 * args.lineages}",  # 30 of each lineage's own
        f"train.snapshot_every={max(1, args.phase1_episodes // 6)}",
        f"train.checkpoint_every={args.turn}",
        "train.checkpoint_buffer=false",
        *args.overrides,
    ]


def lineage_files(phase1: Path, lineages: int) -> list[Path]:
    """The finished lineages of a phase-1 run: ``final.pt`` (lineage 0) and ``lineage<k>.pt``."""
    ckpt = phase1 / "checkpoints"
    return [ckpt / "final.pt", *(ckpt / f"{lineage_name(k)}.pt" for k in range(1, lineages))]


def phase2_overrides(args: argparse.Namespace, learner: str, phase1: Path) -> list[str]:
    """Phase 2: ``learner`` from scratch against the other group's phase-1 lineages."""
    other = next(g for g in GROUPS if g != learner)
    mix = ",".join(str(f) for f in lineage_files(phase1, args.lineages))
    return [
        "env=predator_prey",
        f"+train.fixed_opponents.{other}=[{mix}]",
        f"train.episodes={args.phase2_episodes}",
        "train.exploration_episodes=100",
        f"train.snapshot_every={max(1, args.phase2_episodes // 6)}",
        "train.checkpoint_every=500",
        *args.overrides,
    ]


def preflight(args: argparse.Namespace, phase1: Path) -> str | None:
    """Compose phase 1's config as ``train.py`` will, build its env and networks, and return
    the one-line error, if any: a bad override, or a policy with carried state (an LSTM with
    ``algo.recurrent=true``, POMFQ's Dirichlet counts), whose lineages phase 2 could not play
    as fixed opponents, fails now and not after phase 1's hour."""
    import torch
    from train import compose_config  # scripts/train.py

    from gamfq_trl.envs import make_env
    from gamfq_trl.training.train import build_agents, env_options

    cfg = compose_config(train_arguments(phase1, phase1_overrides(args), args.seed))
    if isinstance(cfg, str):
        return cfg
    try:
        agents = build_agents(make_env(**env_options(cfg)), cfg, torch.device("cpu"))
    except ValueError as err:
        return str(err).splitlines()[0]
    if any(agent.primers for agent in agents.values()):
        return (
            f"algo={cfg.algo.name} carries state from step to step (an LSTM or POMFQ's "
            "Dirichlet counts): phase 2 plays phase 1's lineages as fixed opponents, which "
            "such a policy cannot be yet (use a feed-forward algorithm: gamfq, mfq, mfac, iql)"
        )
    return None


def main(argv: list[str] | None = None) -> int:
    """Train what is not finished, compose the team; return the exit code."""
    args = parse_args(argv)
    root = Path(args.root).resolve()
    phase1 = root / f"phase1_s{args.seed}"
    learners = {g: root / f"{g}_s{args.seed}" for g in GROUPS}
    team = root / f"team_s{args.seed}"
    if args.dry_run:
        plan = [(phase1, phase1_overrides(args))]
        plan += [(run, phase2_overrides(args, g, phase1)) for g, run in learners.items()]
        for run, overrides in plan:
            train_args = train_arguments(run, overrides, args.seed)
            print("$ python scripts/train.py " + shlex.join(train_args))
        sources = " ".join(f"{g}={learners[g]}" for g in GROUPS)
        print(f"$ python scripts/compose_team.py {team} {sources}")
        return 0
    from gamfq_trl.evaluation.compose import compose_team
    from gamfq_trl.evaluation.runs import RunError

    problem = preflight(args, phase1)
    if problem is not None:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    try:
        print(f"phase 1: {phase1}", flush=True)
        train_run(phase1, phase1_overrides(args), args.seed)
        missing = [f for f in lineage_files(phase1, args.lineages) if not f.is_file()]
        if missing:
            raise RuntimeError(
                f"{phase1} has no {missing[0].name}: was it trained with "
                f"train.population={args.lineages}?"
            )
        print(f"phase 2: {', '.join(str(r) for r in learners.values())}", flush=True)
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            futures = [
                pool.submit(train_run, run, phase2_overrides(args, g, phase1), args.seed)
                for g, run in learners.items()
            ]
            for f in futures:
                f.result()
        if not (team / "checkpoints" / "final.pt").is_file():
            compose_team({g: learners[g] for g in GROUPS}, team)
    except (RuntimeError, RunError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    score = "--opponent scripted --rounds 1000 --horizon 10"  # the prey's lead needs ~1000
    print(f"team: {team} (score it: python scripts/pp_compare.py {team} {score})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
