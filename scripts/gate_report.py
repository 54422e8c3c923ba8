"""Which neighbours a trained GAMFQ gate keeps: keep probability by neighbour distance and by
whether the neighbour is in contact with an enemy (an enemy within Chebyshev distance 1).

    python scripts/gate_report.py RUN [--which final] [--opponent chaser] [--steps 200]

Plays the run's greedy group A against ``--opponent`` (``self`` for the run's own group B)
and pools every real neighbour slot of every alive agent. Also reads the keep fraction over
training from the run's episode log (``episodes.jsonl``, or ``episodes.jsonl.gz`` in a
copy; mean over both groups per ``--bin`` episodes).
Prints both tables and writes ``<RUN>/gate_report.json``.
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
    p.add_argument("run", help="a GAMFQ training run directory")
    p.add_argument("--which", default="final", help="final | best | last | averaged | epNNNNN")
    p.add_argument("--opponent", default="chaser", help="random | chaser | scripted | self")
    p.add_argument("--steps", type=int, default=200, help="world steps per world")
    p.add_argument("--num-envs", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bin", type=int, default=50, help="episodes per keep-fraction bin")
    return p.parse_args(argv)


def keep_fraction_curve(episodes: Path, bin_size: int = 50) -> list[dict[str, float]]:
    """Mean ``<group>/keep_fraction`` of the logged training episodes per ``bin_size`` episodes:
    rows ``first``, ``last`` (episode numbers, 1-based) and ``keep``. ``episodes``: the log
    (plain or ``.gz``) or its run directory. Lines without a keep fraction (evaluations,
    other algorithms) and a truncated last line are skipped."""
    from gamfq_trl.training.episode_stats import read_episode_lines

    rows: list[float] = []
    for rec in read_episode_lines(episodes):
        if not isinstance(rec, dict):
            continue
        vals = [v for k, v in rec.items() if k.endswith("/keep_fraction")]
        if vals and "length" in rec:
            rows.append(sum(vals) / len(vals))
    out = []
    for i in range(0, len(rows), bin_size):
        chunk = rows[i : i + bin_size]
        out.append({"first": i + 1, "last": i + len(chunk), "keep": sum(chunk) / len(chunk)})
    return out


def main(argv: list[str] | None = None) -> int:
    """Play, pool the gate's keep probabilities, print and save the table."""
    args = parse_args(argv)
    if args.bin < 1:
        print(f"error: --bin {args.bin}; allowed: an int >= 1", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    from tensordict.nn import set_interaction_type
    from torchrl.envs import Compose, TransformedEnv

    from gamfq_trl.envs import make_env
    from gamfq_trl.evaluation.runs import RunError, load_run
    from gamfq_trl.training.episode_stats import find_episode_log

    try:
        run = load_run(args.run, args.which)
        if run.algo != "gamfq":
            raise RunError(f"{args.run}: algo {run.algo!r} has no learned gate (need gamfq)")
        opp = run if args.opponent == "self" else load_run(args.opponent)
    except (RunError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    opts = {**run.env_options, "num_envs": args.num_envs, "seed": args.seed}
    base = make_env(run.task, **opts)
    ga, gb = base.group_names[:2]
    pa, prim_a = run.group_policy(base, ga)
    pb, prim_b = opp.group_policy(base, gb)
    primers = [p.clone() for p in prim_a + prim_b]
    env = TransformedEnv(base, Compose(*primers)) if primers else base
    by_dist: dict[int, list[float]] = {}
    by_contact: dict[bool, list[float]] = {False: [], True: []}
    td = env.reset()
    with torch.no_grad(), set_interaction_type("deterministic"):
        for _ in range(args.steps):
            td = pb(pa(td))
            keep = torch.sigmoid(td[ga, "gate_logit"])  # [B, n, K]
            real = td[ga, "neighbor_mask"] & td[ga, "mask"][..., None]
            idx = td[ga, "neighbor_index"]
            pos, epos = td[ga, "position"], td[gb, "position"]
            emask = td[gb, "mask"] & (epos >= 0).all(-1)
            npos = pos.gather(1, idx.reshape(idx.shape[0], -1, 1).expand(-1, -1, 2))
            npos = npos.reshape(*idx.shape, 2)  # neighbour positions [B, n, K, 2]
            dist = (npos - pos[:, :, None]).abs().sum(-1)
            cheb = (npos[:, :, :, None] - epos[:, None, None]).abs().amax(-1)  # [B,n,K,m]
            contact = ((cheb <= 1) & emask[:, None, None]).any(-1)
            for d, c, k in zip(dist[real].tolist(), contact[real].tolist(), keep[real].tolist()):
                by_dist.setdefault(int(d), []).append(k)
                by_contact[bool(c)].append(k)
            _, td = env.step_and_maybe_reset(td)
    mean = lambda xs: sum(xs) / len(xs) if xs else float("nan")  # noqa: E731
    table = {
        "run": str(args.run),
        "which": args.which,
        "opponent": args.opponent,
        "by_distance": {d: {"n": len(v), "keep": mean(v)} for d, v in sorted(by_dist.items())},
        "by_contact": {str(c): {"n": len(v), "keep": mean(v)} for c, v in by_contact.items()},
    }
    print("distance  slots  mean keep probability")
    for d, row in table["by_distance"].items():
        print(f"{d:8d} {row['n']:6d}  {row['keep']:.3f}")
    for c, row in table["by_contact"].items():
        print(f"in contact with an enemy={c}: {row['n']} slots, keep {row['keep']:.3f}")
    out = Path(args.run) / "gate_report.json"
    episodes = find_episode_log(args.run)
    if episodes is not None:
        table["keep_fraction_by_episode"] = keep_fraction_curve(episodes, args.bin)
        print("episodes   keep fraction (training, both groups)")
        for row in table["keep_fraction_by_episode"]:
            print(f"{row['first']:4d}-{row['last']:<4d}  {row['keep']:.3f}")
    out.write_text(json.dumps(table, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
