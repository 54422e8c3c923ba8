"""The radius rows of ``report.py``: which opponent scores the runs, and repeated runs."""

from __future__ import annotations

from pathlib import Path

from gamfq_trl.evaluation.faceoff import FaceoffResult
from gamfq_trl.evaluation.report import _ablation_rows


def _run(path: Path, algo: str, seed: int, radius: int, curve: list[float]) -> dict:
    return {
        "path": path,
        "rel": path.name,
        "algo": algo,
        "task": "battle",
        "seed": seed,
        "radius": radius,
        "groups": ["red", "blue"],
        "episodes": len(curve),
        "final": {"red": curve[-1], "blue": curve[-1]},
        "curve": {"red": curve, "blue": curve},
        "checkpoints": [],
    }


def _faceoff(path: Path, opponent: str, wins: int, rounds: int = 4) -> tuple[Path, FaceoffResult]:
    rec = {"half": 1, "length": 10, "side1_reward": 0.0, "side2_reward": 0.0}
    rec |= {"side1_survivors": 1, "side2_survivors": 0}
    records = [{**rec, "side1_result": "win" if i < wins else "loss"} for i in range(rounds)]
    f = FaceoffResult(
        side1=path.name,
        side2=opponent,
        algo1="gamfq",
        algo2=opponent,
        path1=str(path),
        path2=None,
        task="battle",
        rule=None,
        rounds=rounds,
        seed=0,
        num_envs=1,
        which="final",
        records=records,
    )
    return path / f"faceoff_vs_{opponent}.json", f


def test_rows_use_the_opponent_every_run_met_and_count_a_repeated_run_once(tmp_path):
    a, b, twin, c = (tmp_path / n for n in ("a", "b", "twin", "c"))
    runs = [
        _run(a, "gamfq", 0, 6, [1.0, 2.0]),
        _run(b, "gamfq", 1, 6, [1.0, 3.0]),
        _run(twin, "gamfq", 0, 6, [1.0, 2.0]),  # the same training as ``a``, copied again
        _run(c, "gamfq", 0, 2, [0.0, 1.0]),
    ]
    # every run met scripted; only some met random (which every run would win)
    faceoffs = [_faceoff(p, "scripted", w) for p, w in ((a, 1), (b, 3), (twin, 1), (c, 2))]
    faceoffs += [_faceoff(p, "random", 4) for p in (a, b)]
    rows, metric = _ablation_rows(runs, faceoffs)
    assert metric == "win rate vs scripted"
    by_r = {r["radius"]: r for r in rows}
    assert by_r[6]["n"] == 2 and by_r[6]["mean"] == (0.25 + 0.75) / 2  # twin counted once
    assert by_r[2]["n"] == 1 and by_r[2]["mean"] == 0.5
    # a run without any face-off: every run is scored by its final reward instead
    rows, metric = _ablation_rows([*runs, _run(tmp_path / "d", "mfq", 0, 4, [5.0])], faceoffs)
    assert metric.startswith("final team reward")
    assert {r["label"]: r["mean"] for r in rows if r["radius"] == 4} == {"mfq": 5.0}


def test_predator_prey_rows_score_the_steps_to_clear_the_prey(tmp_path):
    # fraction rule: every run wins as predator and loses as prey (0.5); the rows score
    # the steps its predators took to clear scripted's prey instead
    def pp_faceoff(path: Path, pred_steps: list[int]) -> tuple[Path, FaceoffResult]:
        rec = {"side1_reward": 0.0, "side2_reward": 0.0}
        records = [
            {**rec, "half": 1, "side1_group": "predator", "length": n, "side1_result": "win"}
            | {"side1_survivors": 40, "side2_survivors": 0}
            for n in pred_steps
        ] + [
            {**rec, "half": 2, "side1_group": "prey", "length": 9, "side1_result": "loss"}
            | {"side1_survivors": 0, "side2_survivors": 40}
        ]
        f = FaceoffResult(
            side1=path.name, side2="scripted", algo1="mfq", algo2="scripted", path1=str(path),
            path2=None, task="predator_prey", rule="fraction", rounds=len(records), seed=0,
            num_envs=1, which="final", env_options={"n_prey": 20}, records=records,
        )  # fmt: skip
        return path / "faceoff_vs_scripted.json", f

    runs = [
        _run(tmp_path / "r2s0", "mfq", 0, 2, [1.0]) | {"task": "predator_prey"},
        _run(tmp_path / "r2s1", "mfq", 1, 2, [2.0]) | {"task": "predator_prey"},
        _run(tmp_path / "r8s0", "mfq", 0, 8, [3.0]) | {"task": "predator_prey"},
    ]
    faceoffs = [
        pp_faceoff(tmp_path / "r2s0", [10, 20]),
        pp_faceoff(tmp_path / "r2s1", [30]),
        pp_faceoff(tmp_path / "r8s0", [100]),
    ]
    rows, metric = _ablation_rows(runs, faceoffs)
    assert metric == "steps our predators take to clear scripted's prey"
    by_r = {r["radius"]: r for r in rows}
    assert by_r[2]["mean"] == (15.0 + 30.0) / 2 and by_r[2]["n"] == 2  # the prey's 9 left out
    assert by_r[8]["mean"] == 100.0
