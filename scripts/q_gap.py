"""Does a trained run's Q network (or MFAC's critic / actor) tell hitting attacks from missing
ones? A diagnostic for runs that attack but do not hit (docs/reproduction.md "MFAC").

    python scripts/q_gap.py RUN [--which final|last|epNNNNN] [--steps 120] [--num-envs 4]

Plays ``--steps`` steps of ``--num-envs`` worlds with the run's own (exploring) policy for
every group and prints, per group and per head (``action_value``, and ``logits`` for MFAC),
the mean value of hitting attacks, missing attacks and moves on the agent-steps with an enemy
within attack reach, and how often the largest value is a hitting attack
(:func:`gamfq_trl.evaluation.attacks.attack_value_gap`). Bad input: one-line error, exit 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", help="a training run directory")
    p.add_argument("--which", default="final", help="final | best | last | epNNNNN")
    p.add_argument("--steps", type=int, default=120, help="steps per world (default 120)")
    p.add_argument("--num-envs", type=int, default=4, help="worlds (default 4)")
    p.add_argument("--seed", type=int, default=123, help="world seed (default 123)")
    args = p.parse_args(argv)
    if args.steps < 1 or args.num_envs < 1:
        print("error: --steps and --num-envs must be >= 1", file=sys.stderr)
        return 2
    import torch
    from tensordict.nn import TensorDictSequential
    from torchrl.envs import Compose, TransformedEnv

    from gamfq_trl.envs import make_env
    from gamfq_trl.evaluation.attacks import attack_specs, attack_value_gap
    from gamfq_trl.evaluation.runs import RunError, load_run

    torch.set_num_threads(1)
    torch.manual_seed(args.seed)  # the exploring policies sample: the same draws every time
    try:
        run = load_run(args.run, which=args.which)
    except RunError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if run.is_fixed:
        print(f"error: {args.run} is a fixed opponent; give a training run", file=sys.stderr)
        return 2
    base = make_env(
        task=run.task, **{**run.env_options, "num_envs": args.num_envs, "seed": args.seed}
    )
    policies, primers = [], []
    for g in base.group_names:
        policy, prim = run.group_policy(base, g)
        policies.append(policy)
        primers += [x.clone() for x in prim]
    env = TransformedEnv(base, Compose(*primers)) if primers else base
    with torch.no_grad():
        td = env.rollout(args.steps, TensorDictSequential(*policies), break_when_any_done=False)
    print(f"{run.label} ({run.which}.pt), {args.num_envs} x {args.steps} steps")
    for g, spec in attack_specs(base).items():
        for head in ("action_value", "logits"):
            if td.get((g, head), None) is None:
                continue
            gap = attack_value_gap(td, spec, (g, head))
            if not gap:
                print(f"{g} {head}: no agent-step with an enemy within reach")
                continue
            print(
                f"{g} {head}: {int(gap['reach_steps'])} steps in reach; hit {gap['hit']:.4f} "
                f"miss {gap['miss']:.4f} move {gap['move']:.4f}; "
                f"largest is a hit on {gap['argmax_hits']:.0%}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
