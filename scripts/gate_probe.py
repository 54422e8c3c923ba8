"""Keep-fractions of GAMFQ's gates on the synthetic control task (README "GAMFQ's gate").

    python scripts/gate_probe.py                          # every gate, seeds 0-3
    python scripts/gate_probe.py --gates paper score_budget --seeds 0 --set gumbel_tau=0.1

Per gate: the mean over seeds of the keep probability of the informative and of the noise
neighbour slots after training on the selection task, the change of the keep-fraction in the
noise control, and the training seconds of both runs (one torch thread). Per-seed lines are
printed too. See ``gamfq_trl.evaluation.gate_probe``.
"""

from __future__ import annotations

import argparse
import statistics

import torch

from gamfq_trl.algorithms.gamfq import GATES
from gamfq_trl.evaluation.gate_probe import train_gate_probe


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gates", nargs="+", default=list(GATES), choices=list(GATES))
    parser.add_argument("--seeds", default="0,1,2,3", help="comma-separated")
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument(
        "--set", nargs="*", default=[], metavar="FIELD=VALUE", help="GAMFQConfig floats"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    options = {k: float(v) for k, v in (item.split("=", 1) for item in args.set)}
    seeds = [int(s) for s in args.seeds.split(",")]
    rows = []
    for gate in args.gates:
        runs = []
        for seed in seeds:
            sel = train_gate_probe(gate, updates=args.updates, seed=seed, **options)
            ctl = train_gate_probe(
                gate, noise_control=True, updates=args.updates, seed=seed, **options
            )
            runs.append(
                (sel.informative, sel.noise, ctl.after - ctl.before, sel.seconds + ctl.seconds)
            )
            print(
                f"{gate} seed {seed}: informative {sel.informative:.2f} noise {sel.noise:.2f} "
                f"| control {ctl.before:.2f} -> {ctl.after:.2f} | {runs[-1][3]:.1f} s",
                flush=True,
            )
        rows.append((gate, *(statistics.mean(col) for col in zip(*runs))))
    print(
        f"\n| gate | informative keep | noise keep | noise-control change | s (seeds {args.seeds}) |"
    )
    print("|---|---|---|---|---|")
    for gate, inf, noise, change, sec in rows:
        print(f"| `{gate}` | {inf:.2f} | {noise:.2f} | {change:+.2f} | {sec:.1f} |")


if __name__ == "__main__":
    main()
