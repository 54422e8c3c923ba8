"""Can a run's prey network flee like the ``scripted`` prey? A supervised diagnostic for
predator-prey (issue 10 point 4).

    python scripts/prey_imitation.py RUN [--which final] [--fresh] [--iterations 8]
        [--rounds 32] [--horizon 10] [--updates 200] [--score-rounds 100]

The ``scripted`` prey's rule is one line: take the move that ends farthest from the nearest
predator. This script fits the run's prey network (or, with ``--fresh``, the same
architecture from new weights) to that rule by supervised learning, on the states its own
greedy play reaches against the fixed predators (``--fit-against self``: against the run's
own predators, the states of its training; DAgger: play ``--rounds`` worlds for
``--horizon`` steps, label every alive prey with its farthest moves, fit, play again). The
loss is the large-margin loss of learning from demonstrations (Hester et al. 2018, DQfD):
``max_a [Q(s, a) + margin * (a not a farthest move)] - max_{a farthest} Q(s, a)``, so the
greedy move becomes a farthest one without a scale imposed on Q.

It prints, per iteration, the flee rates of the network's own greedy play
(:mod:`gamfq_trl.evaluation.flee`: moves that close on the nearest predator, farthest moves,
cells given away per move), and at the end the fraction of prey kept alive at ``--horizon``
steps against the fixed predators (side-swapped face-offs, as ``pp_compare.py``) before and
after the fit. If the fitted network gives away no cells and keeps as many prey as the
``scripted`` prey do, the prey's observation and network can express fleeing, and what the
trained prey lack is what reinforcement learning made of them. Writes
``<RUN>/prey_imitation_<opponent>[_fit_<fit-against>][_fresh][_<which>].json``; the run's checkpoints are not
touched. Bad input: one-line error, exit 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", help="a predator_prey training run directory")
    p.add_argument("--which", default="final", help="final | best | last | averaged | epNNNNN")
    p.add_argument("--opponent", default="scripted", help="the predators: chaser | scripted")
    p.add_argument(
        "--fit-against",
        default=None,
        help="whose predators play the states fitted on: chaser | scripted | self (the run's "
        "own predators, as in its training); default: --opponent",
    )
    p.add_argument("--fresh", action="store_true", help="fit new weights, not the run's")
    p.add_argument("--iterations", type=int, default=8, help="play-label-fit rounds")
    p.add_argument("--rounds", type=int, default=32, help="worlds played per iteration")
    p.add_argument("--horizon", type=int, default=10, help="steps per world")
    p.add_argument("--updates", type=int, default=200, help="gradient steps per iteration")
    p.add_argument("--batch", type=int, default=32, help="world steps per gradient step")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    p.add_argument("--margin", type=float, default=0.1, help="DQfD margin, in Q units")
    p.add_argument("--score-rounds", type=int, default=100, help="face-off rounds (0: skip)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    for name in ("iterations", "rounds", "horizon", "updates", "batch"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} {getattr(args, name)} must be >= 1")
    if args.score_rounds < 0 or args.score_rounds % 2:
        p.error(f"--score-rounds {args.score_rounds} must be an even number >= 0")
    if not (args.lr > 0 and args.margin > 0):
        p.error(f"--lr {args.lr} and --margin {args.margin} must be > 0")
    return args


def margin_loss(
    q: torch.Tensor, farthest: torch.Tensor, counted: torch.Tensor, margin: float
) -> torch.Tensor:
    """DQfD's large-margin loss with a set of expert moves: ``q`` ``[..., n_moves]``,
    ``farthest`` (bool, same shape) the moves that end farthest from the nearest predator,
    ``counted`` (bool ``[...]``) the agents that count. Zero once a farthest move leads every
    other move by ``margin``."""
    best_expert = q.masked_fill(~farthest, float("-inf")).amax(-1)
    best_any = (q + margin * (~farthest).to(q.dtype)).amax(-1)
    per_agent = (best_any - best_expert)[counted]
    return per_agent.mean() if per_agent.numel() else q.sum() * 0.0


def play(env, policy, hooks, table, predator_width, map_size, horizon, in_keys):
    """One batch of greedy rounds: the value network's inputs per world step, the farthest
    moves and the counted mask, and the flee counts of the moves played."""
    from tensordict.nn import set_interaction_type

    from gamfq_trl.evaluation.flee import FleeCounts, count_moves, move_distances

    for hook in hooks:
        hook()
    inputs, farthest, counted = [], [], []
    total = FleeCounts(0, 0, 0, 0.0)
    with set_interaction_type("deterministic"), torch.no_grad():
        td = env.reset()
        for _ in range(horizon):
            inputs.append(td.select(*in_keys).clone())
            dist, count = move_distances(td, table, predator_width, map_size)
            farthest.append(dist >= dist.amax(-1, keepdim=True))
            counted.append(count)
            td = policy(td)  # acting moves no one: the distances above still hold
            total = total + count_moves(dist, count, td.get(("prey", "action")), table)
            _, td = env.step_and_maybe_reset(td)
    cat = torch.cat
    return cat(inputs), cat(farthest), cat(counted), total


def kept_alive(run, opponent: str, rounds: int, horizon: int, seed: int) -> dict:
    """Fraction of the run's prey alive after ``horizon`` steps against ``opponent``'s
    predators (the prey half of ``rounds`` side-swapped rounds), mean and 95% interval."""
    from gamfq_trl.evaluation.faceoff import faceoff

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from pp_compare import mean_ci, prey_fractions

    result = faceoff(
        run, opponent, rounds=rounds, seed=seed, progress=False, task_options={"max_steps": horizon}
    )
    n_prey = int(run.env_options.get("n_prey", 20))
    return mean_ci(prey_fractions(result.records, "side1", n_prey))


def main(argv: list[str] | None = None) -> int:
    """Fit, report and write the JSON."""
    args = parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    from gamfq_trl.envs import make_env
    from gamfq_trl.evaluation.attacks import env_action_table
    from gamfq_trl.evaluation.faceoff import pair_policy
    from gamfq_trl.evaluation.flee import flee_rates
    from gamfq_trl.evaluation.runs import RunError, eval_env_options, load_run

    fit_against = args.fit_against or args.opponent
    try:
        if args.opponent not in ("chaser", "scripted"):
            raise RunError(f"--opponent {args.opponent!r}: expected chaser or scripted")
        if fit_against not in ("chaser", "scripted", "self"):
            raise RunError(f"--fit-against {fit_against!r}: expected chaser, scripted or self")
        run = load_run(args.run, args.which, task="predator_prey")
        predators = run if fit_against == "self" else load_run(fit_against)
    except (RunError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out: dict = {"run": str(args.run), **vars(args), "fit_against": fit_against}
    if args.score_rounds:
        out["kept_before"] = kept_alive(
            run, args.opponent, args.score_rounds, args.horizon, args.seed
        )
        print(f"kept before   {out['kept_before']['mean']:.3f}")
    net = run.agents["prey"].value_network
    if args.fresh:
        for m in net.modules():
            if m is not net and hasattr(m, "reset_parameters"):
                m.reset_parameters()
    in_keys = list(net.in_keys)
    opts = eval_env_options([predators, run], "predator_prey")
    opts.update(num_envs=args.rounds, seed=args.seed, max_steps=args.horizon)
    base = make_env("predator_prey", **opts)
    env, policy, hooks = pair_policy(base, predators, run, torch.Generator().manual_seed(1))
    table, _, width = env_action_table(base, "prey")
    base.set_seed(args.seed)
    optim = torch.optim.Adam(net.parameters(), lr=args.lr)
    data: list[tuple] = []
    out["iterations_log"] = []
    start = time.time()
    for it in range(args.iterations + 1):
        inputs, farthest, counted, counts = play(
            env, policy, hooks, table, width, base.task.map_size, args.horizon, in_keys
        )
        rates = flee_rates(counts)
        row = {"iteration": it, "prey_steps": counts.steps, **rates}
        if it == args.iterations:
            out["iterations_log"].append(row)
            print(f"iteration {it:2d}  " + "  ".join(f"{k} {v:.3f}" for k, v in rates.items()))
            break
        data.append((inputs, farthest, counted))
        inputs, farthest, counted = (torch.cat(parts) for parts in zip(*data, strict=True))
        losses = []
        for _ in range(args.updates):
            idx = torch.randint(len(inputs), (args.batch,))
            q = net(inputs[idx].clone()).get(("prey", "action_value"))[..., : farthest.shape[-1]]
            loss = margin_loss(q, farthest[idx], counted[idx], args.margin)
            optim.zero_grad(set_to_none=True)
            loss.backward()
            optim.step()
            losses.append(float(loss.detach()))
        row["loss"] = sum(losses[-20:]) / len(losses[-20:])
        out["iterations_log"].append(row)
        shown = "  ".join(f"{k} {v:.3f}" for k, v in rates.items())
        print(f"iteration {it:2d}  {shown}  loss {row['loss']:.4f}  ({time.time() - start:.0f} s)")
    if args.score_rounds:
        out["kept_after"] = kept_alive(
            run, args.opponent, args.score_rounds, args.horizon, args.seed
        )
        print(f"kept after    {out['kept_after']['mean']:.3f}")
    suffix = "" if fit_against == args.opponent else f"_fit_{fit_against}"
    suffix += ("_fresh" if args.fresh else "") + ("" if args.which == "final" else f"_{args.which}")
    path = Path(args.run) / f"prey_imitation_{args.opponent}{suffix}.json"
    path.write_text(json.dumps(out, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
