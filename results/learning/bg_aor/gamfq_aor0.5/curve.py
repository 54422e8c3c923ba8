"""Rebuild curve.csv from the face-off JSONs beside it: python curve.py (run from this folder)."""

import glob
import json
import re

rows = []
for f in sorted(glob.glob("snapshots/*.json")) + sorted(glob.glob("faceoff_*.json")):
    with open(f) as fh:
        d = json.load(fh)
    s = d["summary"]
    seed = re.search(r"_s(\d+)", d["path1"]).group(1)
    which = d["which"] or "final"
    episode = str(int(which[2:])) if which.startswith("ep") else "400 (final)"
    rows.append(
        (
            int(seed),
            episode,
            d["side2"],
            s["rounds"],
            s["win_rate"],
            s["win_low"],
            s["win_high"],
            s["mean_length"],
        )
    )
rows.sort(key=lambda r: (r[0], r[2], int(r[1].split()[0])))
with open("curve.csv", "w") as out:
    out.write("seed,episode,opponent,rounds,win_rate,wilson_low,wilson_high,mean_length\n")
    for r in rows:
        out.write(",".join(str(x) if not isinstance(x, float) else f"{x:.3f}" for x in r) + "\n")
print(len(rows), "rows")
