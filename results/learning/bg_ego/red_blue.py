"""Self-play red/blue balance of one or more runs' ``episodes.jsonl`` (plain or .gz).

One network plays both teams, so a consistent edge for one group is the environment's.
Usage: ``python red_blue.py RUN/episodes.jsonl [...]`` (episodes 51-400).
"""

from __future__ import annotations

import gzip
import json
import statistics as st
import sys


def t_stat(xs: list[float]) -> float:
    return st.mean(xs) / (st.stdev(xs) / len(xs) ** 0.5)


for path in sys.argv[1:]:
    opener = gzip.open if path.endswith(".gz") else open
    rows = [json.loads(line) for line in opener(path)]
    rows = [r for r in rows if 50 < r["episode"] <= 400]
    kills = [r["blue/kills"] - r["red/kills"] for r in rows]
    hits = [r["blue/attack_hits"] - r["red/attack_hits"] for r in rows]
    blue = sum(r["blue/survivors"] > r["red/survivors"] for r in rows)
    red = sum(r["blue/survivors"] < r["red/survivors"] for r in rows)
    se = st.stdev(kills) / len(kills) ** 0.5
    print(
        f"{path}: episodes 51-{rows[-1]['episode']}, blue - red kills per episode "
        f"{st.mean(kills):+.2f} +- {se:.2f} (t {t_stat(kills):+.1f}), hits "
        f"{st.mean(hits):+.1f} (t {t_stat(hits):+.1f}); episodes blue ahead {blue}, red {red}"
    )
