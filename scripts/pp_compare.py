"""Predator-prey against the fixed teams, in the terms that mean something there (issue 10
point 4): the fraction of prey caught by a run's predators against a fixed prey team,
compared with the fixed predators' own catch against the same prey; and the fraction of prey
a run's prey keep alive against fixed predators, compared with the fixed prey's. When the
fixed predators catch every prey, the round lengths compare instead: how fast a run's
predators catch (``steps_our_predators`` vs ``steps_fixed_predators``) and how long a run's
prey hold out against the fixed predators (``steps_our_prey_hold_out`` vs
``steps_fixed_predators``, the fixed prey's time against the same predators).

    python scripts/pp_compare.py RUN [--opponent scripted] [--rounds 100] [--horizon T]

``--opponent`` may also be another run's directory (its final networks): the "fixed" figures
are then that run's own predators against its own prey, so ``--opponent RUN`` (the run
itself) gives what the run's prey keep against the predators they trained with, and
``--opponent OTHER_RUN`` shows whether a run's teams hold up against another seed's (a team
that beats the ``scripted`` one only against its own training partner has learned that
partner, not the task; docs/learning.md). Such files are named
``pp_compare_run-<parent>-<name>...json``.

``--horizon T`` ends every round after T steps (``max_steps=T``; the observation does not
depend on it): the fractions then compare what each team catches, or keeps alive, within T
steps, which still separates the teams when the fixed predators catch every prey of a full
round (on our predator-prey they do so in ~14 steps).

Face-off win rates say little on this task (prey cannot attack, so predators never die and
the side-swapped rate caps at 0.5; README "Evaluation"). Prints means with 95% intervals
(normal approximation over rounds) and writes ``<RUN>/pp_compare_<opponent>.json``
(``..._<which>`` for ``--which`` other than ``final``, then ``_h<T>`` with ``--horizon``, then
``_seed<N>`` for ``--seed`` other than 0; the file records ``rounds`` and ``seed``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import torch


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", help="a predator_prey training run directory")
    p.add_argument(
        "--which", default="final", help="final | best | last | averaged | epNNNNN | lineageK"
    )
    p.add_argument(
        "--opponent",
        default="scripted",
        help="chaser | scripted | random | a predator_prey run directory (its final networks)",
    )
    p.add_argument("--rounds", type=int, default=100, help="rounds per face-off (both halves)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--horizon",
        type=int,
        default=None,
        help="end each round after this many steps (default: the run's max_steps)",
    )
    args = p.parse_args(argv)
    if args.rounds < 2 or (args.horizon is not None and args.horizon < 1):
        p.error(f"--rounds {args.rounds} must be >= 2 and --horizon {args.horizon} >= 1")
    return args


def mean_ci(values: list[float]) -> dict[str, float]:
    """Mean and a normal-approximation 95% interval over rounds."""
    n = len(values)
    m = sum(values) / n
    sd = math.sqrt(sum((v - m) ** 2 for v in values) / max(1, n - 1))
    half = 1.96 * sd / math.sqrt(n)
    return {"mean": m, "low": m - half, "high": m + half, "n": n}


def prey_fractions(records: list[dict], prey_side: str, n_prey: int) -> list[float]:
    """Per round, the fraction of prey alive at the end for the rounds where ``prey_side``
    (``side1`` / ``side2``) played the prey."""
    out = []
    for r in records:
        side1_prey = r["side1_group"] == "prey"
        if (prey_side == "side1") == side1_prey:
            out.append(float(r[f"{prey_side}_survivors"]) / n_prey)
    return out


def predator_lengths(records: list[dict], predator_side: str) -> list[float]:
    """Per round, the round length for the rounds where ``predator_side`` played the
    predators: with every prey caught, a shorter round is a faster catch."""
    out = []
    for r in records:
        side1_pred = r["side1_group"] != "prey"
        if (predator_side == "side1") == side1_pred:
            out.append(float(r["length"]))
    return out


def opponent_label(opponent: str) -> str:
    """The opponent's part of the output file name: a fixed team's name, or
    ``run-<parent>-<name>`` for a run directory."""
    if opponent in ("random", "chaser", "scripted"):
        return opponent
    parts = Path(opponent).resolve().parts[-2:]
    return "run-" + "-".join(parts)


def main(argv: list[str] | None = None) -> int:
    """Play the three face-offs and print the comparison."""
    args = parse_args(argv)
    torch.set_num_threads(1)
    from gamfq_trl.evaluation.faceoff import faceoff
    from gamfq_trl.evaluation.runs import RunError, load_run

    try:
        run = load_run(args.run, args.which, task="predator_prey")
        opponent = load_run(args.opponent, task="predator_prey")
    except (RunError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    n_prey = int(run.env_options.get("n_prey", 20))
    horizon = {} if args.horizon is None else {"max_steps": args.horizon}
    ours = faceoff(
        run,
        opponent,
        rounds=args.rounds,
        seed=args.seed,
        progress=False,
        task_options=horizon,
    )
    fixed_options = {k: v for k, v in run.env_options.items() if k != "view_grid"}
    fixed = faceoff(
        opponent,
        opponent,
        rounds=args.rounds,
        seed=args.seed,
        progress=False,
        task="predator_prey",
        task_options={**fixed_options, **horizon},
    )
    # ours as predators: prey are side 2; ours as prey: side 1
    caught_ours = [1 - f for f in prey_fractions(ours.records, "side2", n_prey)]
    kept_ours = prey_fractions(ours.records, "side1", n_prey)
    fixed_prey = prey_fractions(fixed.records, "side2", n_prey) + prey_fractions(
        fixed.records, "side1", n_prey
    )
    caught_fixed = [1 - f for f in fixed_prey]
    out = {
        "run": str(args.run),
        "which": args.which,
        "opponent": args.opponent,
        "horizon": ours.env_options.get("max_steps"),
        "rounds": args.rounds,
        "seed": args.seed,
        "caught_by_our_predators": mean_ci(caught_ours),
        "caught_by_fixed_predators": mean_ci(caught_fixed),
        "kept_by_our_prey": mean_ci(kept_ours),
        "kept_by_fixed_prey": mean_ci(fixed_prey),
        # the fixed predators catch every prey: the time they take is then the comparison
        "steps_our_predators": mean_ci(predator_lengths(ours.records, "side1")),
        "steps_fixed_predators": mean_ci(
            predator_lengths(fixed.records, "side1") + predator_lengths(fixed.records, "side2")
        ),
        # ...and how long prey hold out against the fixed predators: ours vs the fixed prey
        # (the same fixed-vs-fixed rounds as above, seen from the prey's side)
        "steps_our_prey_hold_out": mean_ci(predator_lengths(ours.records, "side2")),
    }
    for key in [k for k, v in out.items() if isinstance(v, dict)]:
        v = out[key]
        print(f"{key:28s} {v['mean']:.3f} (95% {v['low']:.3f}-{v['high']:.3f}, n={v['n']})")
    suffix = "" if args.horizon is None else f"_h{args.horizon}"
    if args.which != "final":  # a snapshot's figures do not overwrite the final networks'
        suffix = f"_{args.which}{suffix}"
    if args.seed != 0:  # nor do another evaluation seed's
        suffix += f"_seed{args.seed}"
    path = Path(args.run) / f"pp_compare_{opponent_label(args.opponent)}{suffix}.json"
    path.write_text(json.dumps(out, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
