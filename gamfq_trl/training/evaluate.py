"""Periodic evaluation during training: greedy face-offs of the current networks against
fixed opponents (random, chaser, scripted), both sides, with Wilson intervals."""

from __future__ import annotations

from contextlib import nullcontext
from pathlib import Path
from typing import Any

from gamfq_trl.algorithms import GroupAgent
from gamfq_trl.evaluation.opponents import OPPONENTS
from gamfq_trl.training.weights import target_weights

FIXED_OPPONENTS = OPPONENTS
"""Opponent names allowed in ``train.eval_opponents``."""


def evaluate_against_fixed(
    agents: dict[str, GroupAgent],
    config: dict[str, Any],
    run_dir: Path,
    opponents: list[str],
    rounds: int,
    num_envs: int,
    seed: int,
) -> dict[str, float]:
    """Face-offs of the current agents against each fixed opponent, played with the weights
    ``config["train"]["eval_weights"]`` names (the online weights are restored afterwards).

    Returns, per opponent ``o``: ``eval/<o>/win_rate``, ``.../win_low``, ``.../win_high``
    (Wilson 95%), ``.../margin`` (mean survivors of ours minus theirs),
    ``.../attack_accuracy`` and ``.../reach_use`` of our team (pooled over the rounds, left
    out when undefined: no attacks, or no enemy ever within reach), and ``eval/score``:
    the mean win rate over opponents plus 0.001 x mean margin (the tie-break), used to keep
    ``best.pt``.
    """
    from gamfq_trl.evaluation.attacks import ATTACK_KEYS
    from gamfq_trl.evaluation.faceoff import faceoff
    from gamfq_trl.evaluation.runs import LoadedRun

    current = LoadedRun(
        path=run_dir,
        label="training",
        algo=config["algo"]["name"],
        task=config["env"]["task"],
        config=config,
        agents=agents,
        which="current",
        seed=int(config["seed"]),
    )
    out: dict[str, float] = {}
    wins, margins = [], []
    weights = config.get("train", {}).get("eval_weights", "online")
    with target_weights(agents) if weights == "target" else nullcontext():  # one swap for all
        results = {
            opp: faceoff(current, opp, rounds=rounds, num_envs=num_envs, seed=seed, progress=False)
            for opp in opponents
        }
    for opp, res in results.items():
        s = res.summary()
        margin = float(s["side1_mean_survivors"] - s["side2_mean_survivors"])
        out[f"eval/{opp}/win_rate"] = float(s["win_rate"])
        out[f"eval/{opp}/win_low"] = float(s["win_low"])
        out[f"eval/{opp}/win_high"] = float(s["win_high"])
        out[f"eval/{opp}/margin"] = float(margin)
        for key in ATTACK_KEYS:
            if s[f"side1_{key}"] is not None:
                out[f"eval/{opp}/{key}"] = float(s[f"side1_{key}"])
        wins.append(float(s["win_rate"]))
        margins.append(margin)
    out["eval/score"] = sum(wins) / len(wins) + 0.001 * sum(margins) / len(margins)
    return out
