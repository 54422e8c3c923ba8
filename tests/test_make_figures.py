"""``scripts/make_figures.py``: the reproduction figures from the result files alone."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import ROOT, load_script

mf = load_script("make_figures")

VARIANTS = ("gamfq", "mfq")
SEEDS = (0, 1)
OPPONENTS = ("scripted", "chaser", "random")


def _write(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj))


def _episodes(path: Path, groups: tuple[str, str], n: int = 12, keep: bool = True) -> None:
    lines = []
    for ep in range(1, n + 1):
        rec = {"episode": ep, "length": 20, "wall_time": 0.1 * ep, "env_steps": 20 * ep}
        for i, g in enumerate(groups):
            rec[f"{g}/reward"] = -10.0 + ep + i
            rec[f"{g}/kills"] = ep % 3
            if keep:
                rec[f"{g}/keep_fraction"] = 0.1 * (ep % 4)
        lines.append(json.dumps(rec))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


def _task(root: Path, task: str, groups: tuple[str, str], gate: bool) -> Path:
    """A task folder like ``scripts/reproduce.py evaluate`` writes, 2 variants x 2 seeds."""
    d = root / task
    fixed = [
        {
            "variant": v,
            "opponent": o,
            "seeds": len(SEEDS),
            "wins": 7 + i,
            "n": 20,
            "draws": 1,
            "win_rate": (7 + i) / 20,
            "low": 0.2,
            "high": 0.7 + 0.05 * i,
            "per_seed": [0.3, 0.5 + 0.1 * i],
        }
        for i, v in enumerate(VARIANTS)
        for o in OPPONENTS
    ]
    _write(d / "summary.json", {"task": task, "study": "main", "fixed": fixed, "head_to_head": []})
    entries = [f"{v}/s{s}" for v in VARIANTS for s in SEEDS]
    runs = [
        {"name": e, "rating": 950.0 + 25 * i, "low": 900.0, "high": 1100.0, "rounds": 40}
        for i, e in enumerate(entries)
    ]
    algo = [
        {"name": v, "rating": 1000.0 + s, "low": 980.0 + s, "high": 1020.0 + s, "rounds": 80}
        for v, s in zip(VARIANTS, (10, -10))
    ]
    seeds = [{**r, "low": r["low"] - 60, "high": r["high"] + 60, "seeds": 2} for r in algo]
    for r in seeds:
        del r["rounds"]
    rr = {
        "task": task,
        "rule": None,
        "entries": entries,
        "algos": {e: e.split("/")[0] for e in entries},
        "paper_elo": [],
        "ratings": {"run": runs, "algo": algo, "algo_seeds": seeds},
        "matches": [],
    }
    _write(d / "round_robin.json", rr)
    for v in VARIANTS:
        for s in SEEDS:
            _episodes(d / "runs" / v / f"s{s}" / "episodes.jsonl", groups, keep=v == "gamfq")
    if gate:
        for s in SEEDS:
            rep = {
                "run": f"runs/reproduction/main/{task}/gamfq/s{s}",
                "which": "final",
                "opponent": "scripted",
                "by_distance": {str(k): {"n": 10, "keep": 0.1 * k} for k in range(1, 4)},
                "by_contact": {"False": {"n": 5, "keep": 0.2}, "True": {"n": 5, "keep": 0.3}},
            }
            if s == 1:  # seed 0 has no training curve in its report: the log gives it
                rep["keep_fraction_by_episode"] = [
                    {"first": 1, "last": 5, "keep": 0.1},
                    {"first": 6, "last": 10, "keep": 0.2},
                    {"first": 11, "last": 12, "keep": 0.15},
                ]
            _write(d / "gate" / f"gamfq_s{s}_gate_report.json", rep)
    return d


def test_every_figure_of_every_task_is_written(tmp_path, capsys):
    results, out = tmp_path / "results", tmp_path / "figs"
    _task(results, "battle", ("red", "blue"), gate=True)
    _task(results, "predator_prey", ("predator", "prey"), gate=False)
    (results / "README.md").write_text("not a task")
    (results / "notes").mkdir()  # a folder without task files is no task
    assert mf.main(["--results", str(results), "--out", str(out)]) == 0
    expected = {f"battle_{n}.png" for n in mf.MAKERS}
    expected |= {f"predator_prey_{n}.png" for n in mf.MAKERS if n != "gate_keep"}
    assert {p.name for p in out.iterdir()} == expected
    for p in out.iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert 1_000 < p.stat().st_size < 200_000
    captured = capsys.readouterr()
    assert sorted(Path(line).name for line in captured.out.splitlines()) == sorted(expected)
    assert "skip predator_prey_gate_keep.png" in captured.err


def test_gate_report_without_curve_takes_it_from_the_episode_log(tmp_path):
    d = _task(tmp_path, "battle", ("red", "blue"), gate=True)
    reports = mf.gate_reports(d)
    s0, s1 = reports["gamfq"][0], reports["gamfq"][1]
    assert s0["curve_from_log"] and "curve_from_log" not in s1
    # binned like the other report (5 episodes per bin), from the logged keep fractions
    assert [(r["first"], r["last"]) for r in s0["keep_fraction_by_episode"]] == [
        (1, 5),
        (6, 10),
        (11, 12),
    ]


def test_a_task_with_only_some_files_gets_only_those_figures(tmp_path):
    d = tmp_path / "results" / "battle_gathering"
    _write(d / "summary.json", {"task": "battle_gathering", "fixed": []})  # evaluated nothing
    _episodes(d / "runs" / "mfq" / "s0" / "episodes.jsonl", ("red", "blue"), keep=False)
    out = tmp_path / "figs"
    assert mf.main(["--results", str(tmp_path / "results"), "--out", str(out)]) == 0
    assert [p.name for p in out.iterdir()] == ["battle_gathering_training_curves.png"]


def test_gzipped_episode_logs_give_the_same_figures(tmp_path):
    """results/reproduction keeps the logs as ``episodes.jsonl.gz``: same curves, same PNGs."""
    import gzip

    results = tmp_path / "results"
    d = _task(results, "battle", ("red", "blue"), gate=True)
    assert mf.main(["--results", str(results), "--out", str(tmp_path / "plain")]) == 0
    for p in sorted((d / "runs").glob("*/s*/episodes.jsonl")):
        with gzip.GzipFile(p.with_name("episodes.jsonl.gz"), "wb", mtime=0) as f:
            f.write(p.read_bytes())
        p.unlink()
    assert {v: sorted(s) for v, s in mf.find_logs(d).items()} == {v: [0, 1] for v in VARIANTS}
    assert mf.main(["--results", str(results), "--out", str(tmp_path / "gz")]) == 0
    for n in mf.MAKERS:
        name = f"battle_{n}.png"
        assert (tmp_path / "gz" / name).read_bytes() == (tmp_path / "plain" / name).read_bytes()


@pytest.mark.parametrize("make", [False, True], ids=["missing", "empty"])
def test_missing_or_empty_results_folder_exits_2_naming_it(tmp_path, capsys, make):
    results = tmp_path / "nothing_here"
    if make:
        results.mkdir()
    assert mf.main(["--results", str(results), "--out", str(tmp_path / "figs")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(results) in err[0] and err[0].startswith("error:")
    assert not (tmp_path / "figs").exists()


def test_the_committed_battle_results(tmp_path):
    results = ROOT / "results" / "reproduction"
    if not (results / "battle" / "summary.json").is_file():
        pytest.skip("no battle results in this checkout")
    out = tmp_path / "figs"
    assert mf.main(["--results", str(results), "--out", str(out)]) == 0
    names = ["faceoff_bars", "elo_over_seeds", "gate_keep"]
    if mf.find_logs(results / "battle"):  # the episode logs (runs/) may be absent
        names.append("training_curves")
    for n in names:
        p = out / f"battle_{n}.png"
        assert p.is_file() and 1_000 < p.stat().st_size < 200_000, p
