"""The study scripts: learning curves from snapshots (``scripts/score_snapshots.py``) and the
resumable ablation driver (``scripts/ablate.py``), on tiny runs."""

from __future__ import annotations

import csv
import importlib.util

import pytest
from conftest import ROOT, TINY, compose_config

from gamfq_trl.training import train

# the tiny run of conftest.TINY as extra overrides of a study (the study sets the rest)
TINY_SCRIPT_ENV = [
    o for o in TINY if o.startswith(("env.", "train.episodes", "train.warmup", "train.steps"))
] + ["train.checkpoint_buffer=false"]


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_score_snapshots_writes_one_row_per_snapshot_and_opponent(tmp_path):
    run = tmp_path / "runs" / "s0"
    train(compose_config([*TINY, "train.snapshot_every=1", "algo=mfq"]), run)
    script = _script("score_snapshots")
    args = ["--opponents", "random,chaser", "--every", "1", "--rounds", "2", "--out", str(tmp_path)]
    assert script.main([str(run), *args]) == 0
    path = tmp_path / "runs_s0_curve.csv"
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted((r["which"], r["opponent"]) for r in rows) == [
        ("ep00001", "chaser"),
        ("ep00001", "random"),
        ("ep00002", "chaser"),
        ("ep00002", "random"),
    ]
    assert all(int(r["rounds"]) == 2 for r in rows)
    assert (tmp_path / "runs_s0_curve.png").is_file()
    # a rerun plays nothing new
    stamp = path.stat().st_mtime_ns
    assert script.main([str(run), *args]) == 0
    assert path.stat().st_mtime_ns == stamp
    assert script.main([str(tmp_path / "nothing")]) == 2


@pytest.mark.slow
def test_ablate_trains_scores_and_tabulates_one_variant(tmp_path):
    script = _script("ablate")
    argv = ["--study", "learning", "--only", "base", "--seeds", "0", "--rounds", "2"]
    argv += ["--opponents", "random", "--root", str(tmp_path / "runs"), "--out", str(tmp_path)]
    argv += ["--extra", *TINY_SCRIPT_ENV]
    assert script.main(argv) == 0
    table = (tmp_path / "learning.md").read_text()
    assert "| base | 1 |" in table
    assert (tmp_path / "runs" / "base" / "s0" / "faceoffs" / "vs_random.json").is_file()
    assert script.main(["--study", "nope"]) == 2
    assert script.main(["--only", "nope"]) == 2


def test_ablate_lists_its_studies(capsys):
    assert _script("ablate").main(["--list"]) == 0
    out = capsys.readouterr().out
    assert "paper_kill_reward: env.kill_reward=200" in out


@pytest.mark.parametrize(
    ("code", "says"),
    [
        (143, "stopped by SIGTERM; the same command resumes it"),
        (130, "stopped by SIGINT"),
        (1, r"failed \(exit 1\)"),
    ],
)
def test_train_run_tells_a_stopped_run_from_a_failed_one(tmp_path, monkeypatch, code, says):
    import subprocess

    script = _script("ablate")
    monkeypatch.setattr(
        script.subprocess, "run", lambda cmd, **kw: subprocess.CompletedProcess(cmd, code)
    )
    with pytest.raises(RuntimeError, match=says):
        script.train_run(tmp_path / "run", [], seed=0)


def test_train_run_refuses_a_run_started_with_other_overrides(tmp_path, monkeypatch):
    import subprocess

    script = _script("ablate")
    calls = []
    monkeypatch.setattr(
        script.subprocess,
        "run",
        lambda cmd, **kw: calls.append(cmd) or subprocess.CompletedProcess(cmd, 0),
    )
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    recorded = script._task_overrides(script.train_arguments(run, ["algo=mfq"], seed=0))
    (run / ".hydra" / "overrides.yaml").write_text("".join(f"- {a}\n" for a in recorded))
    (run / "episodes.jsonl").write_text("")
    script.train_run(run, ["algo=mfq"], seed=0)  # the same run: trained (resumed) as asked
    assert len(calls) == 1
    with pytest.raises(RuntimeError, match=r"adds \['algo=gamfq'\], drops \['algo=mfq'\]"):
        script.train_run(run, ["algo=gamfq"], seed=0)
    with pytest.raises(RuntimeError, match=r"adds \['seed=1'\]"):
        script.train_run(run, ["algo=mfq"], seed=1)
    assert len(calls) == 1  # refused before anything ran
