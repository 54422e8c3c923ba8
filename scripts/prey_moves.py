"""Do a run's prey flee? Their moves against fixed predators, beside the fixed and random prey.

    python scripts/prey_moves.py RUN [--which final] [--opponent scripted] [--rounds 32] [--horizon 10]

Plays ``--rounds`` greedy rounds of ``--horizon`` steps with the run's prey against the
``--opponent`` predators, then the same with the fixed prey (``--opponent``) and with random
prey, and counts for every alive prey-step whether its move brought it closer to the nearest
predator, whether it was the farthest move, and the cells it gave away
(:mod:`gamfq_trl.evaluation.flee`); for the run's prey also how its Q values rank the moves
(``q_lead``: the greedy move's value minus the best farthest move's, ``q_spread``: best minus
worst allowed move, ``q_scale``: the greedy value's size, all in the loss's reward units).
Prints one line per prey team and writes
``<RUN>/prey_moves_<opponent>[_<which>].json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", help="a predator_prey training run directory")
    p.add_argument("--which", default="final", help="final | best | last | averaged | epNNNNN")
    p.add_argument("--opponent", default="scripted", help="the predators: chaser | scripted")
    p.add_argument("--rounds", type=int, default=32, help="rounds (worlds) per prey team")
    p.add_argument("--horizon", type=int, default=10, help="steps per round")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if args.rounds < 1 or args.horizon < 1:
        p.error(f"--rounds {args.rounds} and --horizon {args.horizon} must be >= 1")
    return args


def prey_move_rates(run, opponent: str, rounds: int, horizon: int, seed: int) -> dict:
    """Flee rates of ``run``'s prey (a :class:`LoadedRun` or a fixed opponent's name)
    against ``opponent``'s predators over ``rounds`` worlds of ``horizon`` steps."""
    from tensordict.nn import set_interaction_type

    from gamfq_trl.envs import make_env
    from gamfq_trl.evaluation.attacks import env_action_table
    from gamfq_trl.evaluation.faceoff import eval_env_options, pair_policy
    from gamfq_trl.evaluation.flee import (
        FleeCounts,
        count_moves,
        flee_rates,
        move_distances,
        move_value_gaps,
    )
    from gamfq_trl.evaluation.runs import load_run

    prey_side = load_run(run) if isinstance(run, str) else run
    predators = load_run(opponent)
    opts = eval_env_options([predators, prey_side], "predator_prey")
    opts.update(num_envs=rounds, seed=seed)
    base = make_env("predator_prey", **opts)
    env, policy, hooks = pair_policy(
        base, predators, prey_side, torch.Generator().manual_seed(seed)
    )
    table, _, predator_width = env_action_table(base, "prey")
    base.set_seed(seed)
    for hook in hooks:
        hook()
    total = FleeCounts(0, 0, 0, 0.0)
    gaps = {"steps": 0, "lead": 0.0, "spread": 0.0, "scale": 0.0}
    with set_interaction_type("deterministic"), torch.no_grad():
        td = env.reset()
        for _ in range(horizon):
            td = policy(td)
            dist, counted = move_distances(td, table, predator_width, base.task.map_size)
            total = total + count_moves(dist, counted, td.get(("prey", "action")), table)
            q = td.get(("prey", "action_value"), None)
            if q is not None:  # a trained prey: how its values rank the farthest moves
                for k, v in move_value_gaps(q, dist, counted).items():
                    gaps[k] += v
            td, root = env.step_and_maybe_reset(td)
            td = root
    out = {"prey_steps": total.steps, **flee_rates(total)}
    if gaps["steps"]:
        out.update({f"q_{k}": gaps[k] / gaps["steps"] for k in ("lead", "spread", "scale")})
    return out


def main(argv: list[str] | None = None) -> int:
    """Score the run's prey, the fixed prey and random prey; print and write the JSON."""
    args = parse_args(argv)
    torch.set_num_threads(1)
    from gamfq_trl.evaluation.runs import RunError, load_run

    try:
        run = load_run(args.run, args.which, task="predator_prey")
    except (RunError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out = {"run": str(args.run), "which": args.which, "opponent": args.opponent}
    out["horizon"], out["rounds"] = args.horizon, args.rounds
    for label, side in (("ours", run), (args.opponent, args.opponent), ("random", "random")):
        rates = prey_move_rates(side, args.opponent, args.rounds, args.horizon, args.seed)
        out[label] = rates
        shown = "  ".join(
            f"{k} {v}" if isinstance(v, int) else f"{k} {v:.3f}" for k, v in rates.items()
        )
        print(f"{label:10s} {shown}")
    suffix = "" if args.which == "final" else f"_{args.which}"
    path = Path(args.run) / f"prey_moves_{args.opponent}{suffix}.json"
    path.write_text(json.dumps(out, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
