"""Self-play reach use over the last 50 episodes against the final score vs scripted, per battle
run: python results/learning/battle_aor/reach_table.py > selfplay_reach_use_vs_scripted.csv"""

import csv
import gzip
import json
import sys
from pathlib import Path

R = Path(__file__).resolve().parents[3]
runs = [
    (
        "default",
        "gamfq",
        0,
        "results/learning/default_check_1217/gamfq_s0_episodes.jsonl.gz",
        "results/learning/default_check_1217/faceoff_gamfq-seed0-s0_vs_scripted.json",
    ),
    (
        "default",
        "gamfq",
        1,
        "results/learning/default_check_1217/gamfq_s1_episodes.jsonl.gz",
        "results/learning/default_check_1217/faceoff_gamfq-seed1-s1_vs_scripted.json",
    ),
    (
        "default",
        "gamfq",
        3,
        "results/learning/default_seeds34/battle_gamfq_s3_episodes.jsonl.gz",
        "results/learning/default_seeds34/faceoff_gamfq-seed3-battle_gamfq_s3_vs_scripted.json",
    ),
    (
        "default",
        "gamfq",
        4,
        "results/learning/default_seeds34/battle_gamfq_s4_episodes.jsonl.gz",
        "results/learning/default_seeds34/faceoff_gamfq-seed4-battle_gamfq_s4_vs_scripted.json",
    ),
    (
        "default",
        "mfq",
        0,
        "results/learning/default_check_1217/mfq_s0_episodes.jsonl.gz",
        "results/learning/default_check_1217/mfq_s0_faceoff_mfq-seed0-s0_vs_scripted.json",
    ),
]
for s in range(5):
    runs.append(
        (
            "pool 0.5",
            "gamfq",
            s,
            f"results/learning/battle_pool/gamfq_s{s}_episodes.jsonl.gz",
            f"results/learning/battle_pool/faceoff_gamfq-seed{s}-gamfq_s{s}_vs_scripted.json",
        )
    )
runs.append(
    (
        "pool 0.5",
        "mfq",
        0,
        "results/learning/battle_pool/mfq_s0_episodes.jsonl.gz",
        "results/learning/battle_pool/faceoff_mfq-seed0-mfq_s0_vs_scripted.json",
    )
)
for s in (0, 1, 3):
    runs.append(
        (
            "pool 0.25",
            "gamfq",
            s,
            f"results/learning/battle_pool/p025/gamfq_p025_s{s}_episodes.jsonl.gz",
            f"results/learning/battle_pool/p025/faceoff_gamfq-seed{s}-gamfq_p025_s{s}_vs_scripted.json",
        )
    )
for a in ("gamfq", "mfq"):
    for s in range(5):
        runs.append(
            (
                "per-hit 0.5",
                a,
                s,
                f"results/learning/battle_aor/{a}_aor0.5_s{s}_episodes.jsonl.gz",
                f"results/learning/battle_aor/{a}_aor0.5/faceoff_{a}-seed{s}-{a}_aor0.5_s{s}_vs_scripted.json",
            )
        )
out = []
for setting, algo, seed, ep, fo in runs:
    ep, fo = R / ep, R / fo
    if not ep.exists() or not fo.exists():
        continue
    op = gzip.open if ep.suffix == ".gz" else open
    with op(ep, "rt") as fh:
        rows = [json.loads(line) for line in fh]
    last = [r for r in rows if r["episode"] > rows[-1]["episode"] - 50]
    ru = [
        r[k]
        for r in last
        for k in ("red/reach_use", "blue/reach_use")
        if isinstance(r.get(k), (int, float))
    ]
    d = json.loads(fo.read_text())
    wins = d["summary"]["wins"]
    out.append(
        dict(
            setting=setting,
            algo=algo,
            seed=seed,
            selfplay_reach_use_last50=round(sum(ru) / len(ru), 3),
            selfplay_length_last50=round(sum(r["length"] for r in last) / len(last), 1),
            wins_vs_scripted=wins,
            rounds=d["rounds"],
        )
    )
w = csv.DictWriter(sys.stdout, fieldnames=list(out[0]))
w.writeheader()
w.writerows(out)
