"""``scripts/reproduce.py`` (issue 12's study): the plan, skip/resume/chunk logic, the Hydra
launcher commands, bad input, and a tiny train -> evaluate -> report round trip."""

from __future__ import annotations

import gzip
import importlib.util
import json
import sys
from pathlib import Path

import pytest
from conftest import ROOT
from test_studies import TINY_SCRIPT_ENV

# the tiny run as --extra (the study sets env= and algo=; --episodes sets train.episodes)
TINY_EXTRA = [o for o in TINY_SCRIPT_ENV if not o.startswith("train.episodes")]
TINY_EXTRA += ["train.checkpoint_every=1"]


def _script(name: str):
    spec = importlib.util.spec_from_file_location(f"_rep_{name}", ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


rep = _script("reproduce")


def _plan(argv: list[str]):
    return rep.plan_runs(rep.parse_args(argv))


def _fake(run, root: Path, *names: str) -> None:
    ckpt = run.dir(root) / "checkpoints"
    ckpt.mkdir(parents=True, exist_ok=True)
    for n in names:
        (ckpt / n).write_bytes(b"")


def test_chunks_split_the_run_list_once_and_deterministically():
    full = _plan(["train", "--task", "battle"])
    assert len(full) == 15 and [r.seed for r in full[:5]] == [0] * 5  # seed-major
    for n in (1, 2, 3, 4, 7, 15, 20):
        parts = [
            _plan(["train", "--task", "battle", "--chunk", f"{i}/{n}"]) for i in range(1, n + 1)
        ]
        assert [r for p in parts for r in p] == full
    assert {r.seed for r in _plan(["train", "--task", "battle", "--chunk", "2/3"])} == {1}
    radius = _plan(["radius", "--task", "predator_prey"])
    assert len(radius) == 16 and {r.variant for r in radius} >= {"gamfq_r2", "mfq_r8"}


def test_plan_statuses_and_hydra_commands(tmp_path):
    runs = _plan(["train", "--task", "battle", "--algos", "gamfq,mfq", "--seeds", "0", "1"])
    done, resume = runs[0], runs[1]  # gamfq s0 finished, mfq s0 cut
    _fake(done, tmp_path, "final.pt", "last.pt")
    _fake(resume, tmp_path, "last.pt")
    by = rep.print_plan(runs, tmp_path, "plan")
    assert by["done"] == [done] and by["resume"] == [resume] and len(by["train"]) == 2
    cmds = rep.hydra_commands(runs, tmp_path, "joblib", 2, ["train.episodes=3"])
    assert len(cmds) == 2  # gamfq,mfq seed 1 in one sweep; the resume alone
    sweep, again = (" ".join(c) for c in cmds)
    assert "-m hydra/launcher=joblib env=battle algo=gamfq,mfq seed=1 " in sweep
    assert "hydra.launcher.n_jobs=2" in sweep and "train.episodes=3" in sweep
    assert f"hydra.sweep.dir={tmp_path / 'main' / 'battle'}" in sweep
    assert "hydra.sweep.subdir=${algo.name}/s${seed}" in sweep and "train.resume" not in sweep
    assert "algo=mfq seed=0 " in again and f"train.resume={resume.dir(tmp_path)}" in again
    slurm = rep.hydra_commands(runs, tmp_path, "slurm", 8, [])
    assert "hydra.launcher.array_parallelism=8" in " ".join(slurm[0])
    # submitit_local has no parallelism limit: sweeps of at most --jobs runs
    local = rep.hydra_commands(runs[2:], tmp_path, "submitit_local", 1, [])
    assert [c[5] for c in local] == ["algo=gamfq", "algo=mfq"]
    # the radius study's full algo x R x seed product is one sweep
    radius = _plan(["radius", "--task", "battle", "--radii", "2,4"])
    (cmd,) = rep.hydra_commands(radius, tmp_path, "slurm", 8, [])
    assert "algo=gamfq,mfq env.radius=2,4 seed=0,1" in " ".join(cmd)
    assert "hydra.sweep.subdir=${algo.name}_r${env.radius}/s${seed}" in cmd


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--task", "nope"],
        ["train", "--task", "battle", "--algos", "gamfq,nope"],
        ["train", "--task", "battle", "--chunk", "3/2"],
        ["train", "--task", "battle", "--chunk", "x"],
        ["train", "--task", "battle", "--seeds", "0", "0"],
        ["train", "--task", "battle", "--launcher", "pbs"],
        ["train", "--task", "battle", "--jobs", "0"],
        ["train", "--task", "battle", "--extra", "algo.lr=abc"],
        ["radius", "--task", "battle_gathering"],
        ["radius", "--task", "battle", "--radii", "2,x"],
        ["evaluate", "--task", "battle"],  # nothing trained under --root
        ["evaluate", "--task", "battle", "--study", "nope"],
        ["evaluate", "--task", "battle", "--opponents", "nobody"],
        ["train", "--task", "battle", "--no-such-flag"],
        ["evaluate", "--task", "battle", "--cached-only", "--out", "/nonexistent"],
        ["verify", "--task", "nope"],
        ["publish", "--task", "nope"],
        ["publish", "--task", "battle", "--study", "nope"],
        ["verify", "--task", "battle_gathering", "--study", "radius"],
        ["verify", "--task", "battle", "--out", "/nonexistent"],  # no copies to compare with
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, tmp_path, capsys):
    try:
        rc = rep.main([*argv, "--root", str(tmp_path / "runs")])
    except SystemExit as stop:  # argparse's own errors
        rc = stop.code
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err
    assert not (tmp_path / "runs").exists()


def test_dry_run_prints_the_plan_and_touches_nothing(tmp_path, capsys):
    argv = ["radius", "--task", "battle", "--seeds", "0", "--launcher", "slurm", "--dry-run"]
    # an empty --out: the repository's own published runs would be skipped
    out_dir = tmp_path / "results"
    assert rep.main([*argv, "--root", str(tmp_path / "runs"), "--out", str(out_dir)]) == 0
    out = capsys.readouterr().out
    assert "8 to train" in out and "train.py -m hydra/launcher=slurm" in out
    assert list(tmp_path.iterdir()) == []


def test_copy_run_gzips_the_episode_log_deterministically(tmp_path):
    import gzip
    import os

    from gamfq_trl.training.episode_stats import read_episode_log

    src, dst = tmp_path / "src", tmp_path / "dst"
    (src / "checkpoints").mkdir(parents=True)
    (src / "checkpoints" / "final.pt").write_bytes(b"weights")
    (src / ".hydra").mkdir()
    (src / ".hydra" / "config.yaml").write_text("seed: 0\n")
    recs = [{"episode": e, "length": 5, "red/reward": 1.5 * e} for e in range(1, 4)]
    (src / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    dst.mkdir()
    (dst / "episodes.jsonl").write_text("stale\n")  # an older, uncompressed copy
    rep.copy_run(src, dst)
    gz = dst / "episodes.jsonl.gz"
    assert not (dst / "episodes.jsonl").exists() and gz.is_file()
    assert not (dst / "checkpoints").exists()  # the networks: publish_policy, not a copy
    assert read_episode_log(dst) == recs
    assert gzip.decompress(gz.read_bytes()) == (src / "episodes.jsonl").read_bytes()
    first = gz.read_bytes()
    assert first[4:8] == b"\0\0\0\0"  # gzip header mtime 0: same bytes on every rerun
    stamp = gz.stat().st_mtime_ns
    rep.copy_run(src, dst)  # up to date: kept as it is
    assert gz.stat().st_mtime_ns == stamp
    os.utime(src / "episodes.jsonl", ns=(stamp + 10**9, stamp + 10**9))  # a newer source
    rep.copy_run(src, dst)
    assert gz.stat().st_mtime_ns == stamp + 10**9 and gz.read_bytes() == first


def test_train_skip_evaluate_report_end_to_end(tmp_path, capsys):
    root, out = tmp_path / "runs", tmp_path / "results"
    argv = ["train", "--task", "battle", "--algos", "gamfq,mfq", "--seeds", "0"]
    argv += ["--episodes", "2", "--root", str(root), "--out", str(out), "--extra", *TINY_EXTRA]
    assert rep.main(argv) == 0
    assert "python scripts/reproduce.py publish --task battle --study main" in (
        capsys.readouterr().out
    )
    final = root / "main" / "battle" / "gamfq" / "s0" / "checkpoints" / "final.pt"
    assert not (final.parent / "last.pt").exists()  # pruned: finished runs need no buffers
    stamp = final.stat().st_mtime_ns
    assert rep.main(argv) == 0  # a rerun trains nothing
    assert "2 finished (skipped)" in capsys.readouterr().out and final.stat().st_mtime_ns == stamp
    ev = ["evaluate", "--task", "battle", "--rounds", "2", "--num-envs", "1", "--n-boot", "10"]
    assert rep.main([*ev, "--root", str(root), "--out", str(out), "--no-progress"]) == 0
    task = out / "battle"
    capsys.readouterr()
    assert rep.main([*ev, "--root", str(root), "--out", str(out), "--dry-run"]) == 0
    plan = capsys.readouterr().out  # the plan counts what a rerun would replay from the cache
    assert (
        "1 round-robin pairs x 2 rounds (1 cached), 4 fixed face-offs x 2 rounds (4 cached)" in plan
    )
    assert (
        rep.main([*ev, "--rounds", "4", "--root", str(root), "--out", str(out), "--dry-run"]) == 0
    )
    assert "(0 cached)" in capsys.readouterr().out  # other rounds: nothing reusable
    assert (task / "runs" / "mfq" / "s0" / "checkpoints" / "policy.pt").is_file()
    assert not (task / "runs" / "mfq" / "s0" / "checkpoints" / "final.pt").exists()
    assert (task / "runs" / "mfq" / "s0" / "episodes.jsonl.gz").is_file()
    assert not (task / "runs" / "mfq" / "s0" / "episodes.jsonl").exists()
    assert len(list((task / "vs_fixed").glob("faceoff_*_vs_*.json"))) == 4
    summary = json.loads((task / "summary.json").read_text())
    # the same evaluation replayed in two processes (--jobs 2) gives the same summary
    import shutil

    for sub in ("vs_fixed", "faceoffs"):
        shutil.rmtree(task / sub)
    assert (
        rep.main([*ev, "--jobs", "2", "--root", str(root), "--out", str(out), "--no-progress"]) == 0
    )
    assert json.loads((task / "summary.json").read_text()) == summary
    assert {(r["variant"], r["opponent"]) for r in summary["fixed"]} == {
        (a, o) for a in ("gamfq", "mfq") for o in ("scripted", "random")
    }
    # one seed per variant: a mean over seeds but no interval over them
    assert all(r["seed_low"] is None and r["seed_mean"] == r["win_rate"] for r in summary["fixed"])
    assert "95% over seeds" in (task / "summary.md").read_text()
    assert "ELO Score1" in (task / "round_robin.md").read_text()
    assert (task / "faceoff_bars.png").is_file()
    # the runs trained here match their copies; a changed copy is found, episode and field
    capsys.readouterr()
    verify = ["verify", "--task", "battle", "--root", str(root), "--out", str(out)]
    assert rep.main(verify) == 0
    assert "gamfq/s0: identical over 2 of 2 episodes" in capsys.readouterr().out
    log = task / "runs" / "mfq" / "s0" / "episodes.jsonl.gz"
    with gzip.open(log, "rt") as f:
        rows = [json.loads(line) for line in f]
    rows[1]["red/loss"] = -1.0
    rows[0]["wall_time"] = 0.0  # timing is not compared
    with gzip.open(log, "wt") as f:
        f.writelines(json.dumps(r) + "\n" for r in rows)
    assert rep.main(verify) == 1
    assert "mfq/s0: differs after 1 identical episodes (episode 2: red/loss" in (
        capsys.readouterr().out
    )
    # the report from the copied data alone, without the training folder
    shutil.rmtree(root)
    assert _script("report").main([str(out), "--faceoff-rounds", "0"]) == 0
    md = (out / "report.md").read_text()
    assert "## Training curves" in md and "## Round-robin (`battle/round_robin.md`)" in md
    assert "## Study summary (`battle/summary.md`)" in md and "### Against the fixed" in md
    # checkpoints gone (a new machine) and one fixed face-off lost: --cached-only rebuilds
    # the tables from what is cached, loads nothing, and names what was not played
    for ckpt in task.glob("runs/*/s*/checkpoints/policy.pt"):
        ckpt.unlink()
    (task / "vs_fixed" / "faceoff_mfq_s0_vs_random.json").unlink()
    (task / "summary.json").unlink()
    capsys.readouterr()
    assert rep.main([*ev, "--out", str(out), "--cached-only"]) == 0
    printed = capsys.readouterr().out
    assert "2 runs, 1 of 1 pairs, 3 of 4 fixed face-offs" in printed
    assert "not played: mfq/s0 v random" in printed
    cached = json.loads((task / "summary.json").read_text())
    assert cached["not_played"] == ["mfq/s0 v random"]
    assert cached["head_to_head"] == summary["head_to_head"]  # the same pair, the same table
    assert [r for r in cached["fixed"] if r["opponent"] == "scripted"] == [
        r for r in summary["fixed"] if r["opponent"] == "scripted"
    ]
    assert "**Incomplete**: 1 face-off(s) not played" in (task / "summary.md").read_text()


@pytest.mark.slow
def test_submitit_local_launcher_trains_then_skips(tmp_path, capsys):
    argv = ["train", "--task", "battle", "--algos", "mfq", "--seeds", "0", "1", "--episodes", "2"]
    argv += ["--launcher", "submitit_local", "--root", str(tmp_path)]
    argv += ["--out", str(tmp_path / "results"), "--extra", *TINY_EXTRA]
    assert rep.main(argv) == 0
    runs = [tmp_path / "main" / "battle" / "mfq" / f"s{s}" for s in (0, 1)]
    assert all((r / "checkpoints" / "final.pt").is_file() for r in runs)
    assert all((r / ".hydra" / "config.yaml").is_file() for r in runs)
    capsys.readouterr()
    assert rep.main(argv) == 0
    out = capsys.readouterr().out
    assert "2 finished (skipped)" in out and "$ python" not in out


def test_prune_finished_drops_last_pt_of_finished_runs_only(tmp_path, capsys):
    runs = _plan(["train", "--task", "battle", "--algos", "gamfq,mfq", "--seeds", "0"])
    _fake(runs[0], tmp_path, "final.pt", "last.pt")
    _fake(runs[1], tmp_path, "last.pt")  # cut: needs last.pt to resume
    rep.prune_finished(runs, tmp_path)
    assert not (runs[0].dir(tmp_path) / "checkpoints" / "last.pt").exists()
    assert (runs[0].dir(tmp_path) / "checkpoints" / "final.pt").exists()
    assert (runs[1].dir(tmp_path) / "checkpoints" / "last.pt").exists()
    assert "removed" in capsys.readouterr().out
    assert rep.parse_args(["train", "--task", "battle", "--keep-last"]).keep_last


def test_radius_runs_at_the_default_radius_reuse_the_finished_main_run(tmp_path, capsys):
    twin = rep.Run("main", "battle", "gamfq", 0)
    _fake(twin, tmp_path, "final.pt")
    runs = _plan(["radius", "--task", "battle", "--algos", "gamfq", "--seeds", "0", "1"])
    rep.link_main_study_twins(runs, tmp_path, dry_run=True)
    assert not (tmp_path / "radius").exists()  # a dry run touches nothing
    rep.link_main_study_twins(runs, tmp_path, dry_run=False)
    r6 = next(r for r in runs if r.radius == 6 and r.seed == 0)
    assert r6.dir(tmp_path).is_symlink() and r6.status(tmp_path) == "done"
    assert r6.dir(tmp_path).resolve() == twin.dir(tmp_path).resolve()
    others = [r for r in runs if r is not r6]
    assert all(not r.dir(tmp_path).exists() for r in others)  # seed 1 has no finished twin
    pp = _plan(["radius", "--task", "predator_prey", "--algos", "gamfq", "--seeds", "0"])
    assert all(rep.main_study_twin(r) is None for r in pp)  # its default R differs per group


def test_evaluate_refuses_to_overwrite_runs_whose_checkpoints_are_elsewhere(tmp_path, capsys):
    """A new machine has the committed copies (episode logs, face-offs) of earlier runs but
    not their checkpoints: evaluating only the runs trained here would replace their tables."""
    root, out = tmp_path / "runs", tmp_path / "results"
    for variant in ("gamfq", "mfq"):
        _fake(rep.Run("main", "battle", variant, 1), root, "final.pt")
    old = out / "battle" / "runs" / "pomfq" / "s0"
    old.mkdir(parents=True)
    (old / "episodes.jsonl.gz").write_bytes(b"")
    argv = ["evaluate", "--task", "battle", "--root", str(root), "--out", str(out)]
    assert rep.main(argv) == 2
    err = capsys.readouterr().err
    assert "1 evaluated run(s) whose checkpoints are not under" in err and "pomfq/s0" in err
    assert not (out / "battle" / "summary.json").exists()
    done = rep.collect_finished(root, "main", "battle", [])[0]
    assert rep.evaluated_elsewhere(out / "battle", done) == ["pomfq/s0"]
    (old / "checkpoints").mkdir()
    (old / "checkpoints" / "final.pt").write_bytes(b"")  # an older copy with its checkpoint
    assert rep.evaluated_elsewhere(out / "battle", done) == []
    (old / "checkpoints" / "final.pt").unlink()
    (old / "checkpoints" / "policy.pt").write_bytes(b"")  # or its published networks
    assert rep.evaluated_elsewhere(out / "battle", done) == []
    assert rep.published_runs(out / "battle", done, []) == [old]


def _pp_faceoff(side1: str, side2: str, pred_len: int, prey_len: int, path: Path) -> None:
    """A two-round predator-prey face-off JSON: side 1 as predator clears the prey in
    ``pred_len`` steps, then as prey holds out ``prey_len`` steps (fraction rule: 1-0-1)."""
    from gamfq_trl.evaluation.faceoff import FaceoffResult

    def rec(half: int, group: str, length: int) -> dict:
        pred1 = group == "predator"
        return {
            "round": half - 1, "half": half, "side1_group": group, "length": length,
            "side1_result": "win" if pred1 else "loss", "side1_reward": 0.0,
            "side2_reward": 0.0, "side1_survivors": 40 if pred1 else 0,
            "side2_survivors": 0 if pred1 else 40,
        }  # fmt: skip

    FaceoffResult(
        side1=side1, side2=side2, algo1=side1.split("/")[0], algo2=side2.split("/")[0],
        path1=None, path2=None, task="predator_prey", rule="fraction", rounds=2, seed=0,
        num_envs=1, which="final", env_options={"n_prey": 20, "max_steps": 500},
        records=[rec(1, "predator", pred_len), rec(2, "prey", prey_len)],
    ).to_json(path)  # fmt: skip


def test_predator_prey_summary_scores_roles_not_win_rates(tmp_path, capsys):
    # the radius study on predator-prey from cached face-offs: R=2 predators clear the
    # scripted prey in 20 steps, R=4 in 40; the prey hold out 10 and 12 steps
    out = tmp_path / "results"
    task = out / "radius" / "predator_prey"
    labels = {"gamfq_r2/s0": (20, 10), "gamfq_r4/s0": (40, 12)}
    for label, (pred_len, prey_len) in labels.items():
        (task / "runs" / label).mkdir(parents=True)
        _pp_faceoff(label, "scripted", pred_len, prey_len, rep.fixed_path(task, label, "scripted"))
    from gamfq_trl.evaluation.tournament import pair_cache_name

    a, b = labels
    _pp_faceoff(a, b, 30, 50, task / "faceoffs" / pair_cache_name(a, b))
    argv = ["evaluate", "--study", "radius", "--task", "predator_prey", "--rounds", "2"]
    assert rep.main([*argv, "--out", str(out), "--n-boot", "10", "--cached-only"]) == 0
    summary = json.loads((task / "summary.json").read_text())
    steps = {(r["variant"], r["role"]): r["length"]["mean"] for r in summary["fixed_by_role"]}
    assert steps == {
        ("gamfq_r2", "predator"): 20.0,
        ("gamfq_r2", "prey"): 10.0,
        ("gamfq_r4", "predator"): 40.0,
        ("gamfq_r4", "prey"): 12.0,
    }
    assert all(r["win_rate"] == 0.5 for r in summary["fixed"])  # why roles are scored instead
    assert (task / "radius_predator_steps_vs_scripted.png").is_file()
    assert (task / "radius_prey_steps_vs_scripted.png").is_file()
    assert not (task / "radius_vs_scripted.png").exists()  # a flat 0.5 line says nothing
    md = (task / "summary.md").read_text()
    assert "## Predator-prey by role against the fixed opponents" in md
    assert "| gamfq_r4 | scripted | predator | 1 | 1 | 40.0 (40.0-40.0) |" in md
    roles = json.loads((task / "pp_roles.json").read_text())  # the round-robin by role
    assert roles["matrix"]["gamfq_r2"]["gamfq_r4"]["length"] == 30.0
    assert roles["matrix"]["gamfq_r4"]["gamfq_r2"]["length"] == 50.0


def test_play_missing_plays_only_what_the_cache_lacks(tmp_path, capsys):
    """A new machine with one run retrained: ``--play-missing`` plays the pairs the cache
    lacks among the runs here, checks the retrained run is the evaluated one, and writes the
    tables over every run from the cache."""
    root, out = tmp_path / "runs", tmp_path / "results"
    argv = ["train", "--task", "battle", "--algos", "mfq", "--seeds", "0", "1", "2"]
    argv += ["--episodes", "1", "--root", str(root), "--extra", *TINY_EXTRA]
    assert rep.main(argv) == 0
    ev = ["evaluate", "--task", "battle", "--rounds", "2", "--fixed-rounds", "0"]
    ev += ["--num-envs", "1", "--n-boot", "10", "--no-progress", "--out", str(out)]
    assert rep.main([*ev, "--root", str(root)]) == 0
    task = out / "battle"
    full = json.loads((task / "summary.json").read_text())["head_to_head"]
    # the machine is replaced: s2's checkpoints are gone, s0 v s1 was never cached
    for ckpt in [*root.glob("main/battle/mfq/s2/checkpoints"), task / "runs/mfq/s2/checkpoints"]:
        for f in ckpt.iterdir():
            f.unlink()
    pair = task / "faceoffs" / "faceoff_mfq_s0__mfq_s1.json"
    from gamfq_trl.evaluation.faceoff import load_faceoff_json

    first = load_faceoff_json(pair)
    pair.unlink()
    # s1 retrained on the new machine: the same episodes, other wall times, a newer file
    here = root / "main" / "battle" / "mfq" / "s1" / "episodes.jsonl"
    rows = [json.loads(line) for line in here.read_text().splitlines()]
    here.write_text("".join(json.dumps(r | {"wall_time": 1e6}) + "\n" for r in rows))
    log_copy = task / "runs" / "mfq" / "s1" / "episodes.jsonl.gz"
    committed = log_copy.read_bytes()
    # ... and resumed there: its config names that machine's run dir
    cfg_here = root / "main" / "battle" / "mfq" / "s1" / ".hydra" / "config.yaml"
    cfg_here.write_text(cfg_here.read_text().replace("resume: null", "resume: /elsewhere/s1"))
    cfg_copy = task / "runs" / "mfq" / "s1" / ".hydra" / "config.yaml"
    committed_cfg = cfg_copy.read_bytes()
    assert b"resume: null" in committed_cfg
    assert rep.main([*ev, "--root", str(root)]) == 2  # would drop s2's results
    assert "--play-missing" in capsys.readouterr().err
    assert rep.main([*ev, "--root", str(root), "--play-missing"]) == 0
    printed = capsys.readouterr().out
    assert "3 runs, 3 of 3 pairs" in printed and "not played" not in printed
    assert pair.is_file()  # played again, the others came from the cache
    assert log_copy.read_bytes() == committed  # the original's log (and wall times) kept
    assert cfg_copy.read_bytes() == committed_cfg  # and its config
    summary = json.loads((task / "summary.json").read_text())
    assert summary["head_to_head"] == full and summary["not_played"] == []
    # a retrained run that is not the evaluated one is refused before anything is played
    log = task / "runs" / "mfq" / "s1" / "episodes.jsonl.gz"
    with gzip.open(log, "rt") as f:
        rows = [json.loads(line) for line in f]
    rows[0]["red/loss"] = -1.0
    with gzip.open(log, "wt") as f:
        f.writelines(json.dumps(r) + "\n" for r in rows)
    pair.unlink()
    assert rep.main([*ev, "--root", str(root), "--play-missing"]) == 2
    assert "not the run evaluated before" in capsys.readouterr().err and not pair.exists()
    assert rep.main([*ev, "--root", str(root), "--play-missing", "--cached-only"]) == 2
    # a machine with no runs at all: the published policies play the missing pair, and play
    # it as the first evaluation did
    log.write_bytes(committed)
    import shutil

    shutil.rmtree(root)
    capsys.readouterr()
    assert rep.main([*ev, "--root", str(root), "--play-missing"]) == 0
    printed = capsys.readouterr().out
    assert (
        "0 finished runs here, 2 more published from elsewhere" in printed
        and "3 runs, 3 of 3 pairs" in printed
    )
    assert load_faceoff_json(pair).records == first.records


@pytest.mark.parametrize("study,task", [("main", "battle_gathering"), ("radius", "predator_prey")])
def test_the_study_copies_are_committed_and_the_checkpoints_are_not(study, task):
    """The radius study's run copies sit one folder deeper than the main study's; a
    ``.gitignore`` exception that only let the main study's through lost the radius runs'
    episode logs and configs (found 2026-12-19)."""
    import shutil
    import subprocess

    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs the git checkout")
    args = rep.parse_args(["evaluate", "--study", study, "--task", task])
    copy = rep.task_out(args) / "runs" / "gamfq" / "s0"

    def ignored(rel: Path) -> bool:
        cmd = ["git", "check-ignore", "-q", "--no-index", str(copy / rel)]
        return subprocess.run(cmd, cwd=ROOT).returncode == 0

    kept = [Path("episodes.jsonl.gz"), Path(".hydra/config.yaml"), rep.POLICY]
    assert [ignored(rel) for rel in kept] == [False, False, False]
    assert ignored(Path("checkpoints/final.pt")) and ignored(Path("checkpoints/last.pt"))


def test_publish_copies_finished_runs_without_playing(tmp_path, capsys):
    root, out = tmp_path / "runs", tmp_path / "results"
    pub = ["publish", "--task", "battle", "--root", str(root), "--out", str(out)]
    assert rep.main(pub) == 2 and "no finished runs" in capsys.readouterr().err
    argv = ["train", "--task", "battle", "--algos", "mfq", "--seeds", "0"]
    argv += ["--episodes", "1", "--root", str(root), "--out", str(out), "--extra", *TINY_EXTRA]
    assert rep.main(argv) == 0
    assert rep.main(pub) == 0
    assert "published mfq/s0" in capsys.readouterr().out
    copy = out / "battle" / "runs" / "mfq" / "s0"
    files = [copy / "episodes.jsonl.gz", copy / ".hydra" / "config.yaml", copy / rep.POLICY]
    assert all(f.is_file() for f in files)
    assert not (out / "battle" / "faceoffs").exists() and not (out / "battle" / "vs_fixed").exists()
    stamps = [f.stat().st_mtime_ns for f in files]
    assert rep.main(pub) == 0  # published already: kept as it is
    assert [f.stat().st_mtime_ns for f in files] == stamps
    with gzip.open(files[0], "wt") as f:  # another training under the same name
        f.write(json.dumps({"episode": 1, "length": 3}) + "\n")
    assert rep.main(pub) == 2 and "not the run evaluated before" in capsys.readouterr().err


def test_train_skips_runs_published_from_another_machine(tmp_path, capsys):
    """A run whose checkpoints are gone (new machine) but whose copy under --out holds
    policy.pt is not retrained; without the copy it would be."""
    root, out = tmp_path / "runs", tmp_path / "results"
    runs = _plan(["train", "--task", "battle", "--algos", "gamfq,mfq", "--seeds", "0", "1"])
    published = runs[1]  # mfq s0
    policy = published.copy_dir(out) / rep.POLICY
    assert policy == out / "battle" / "runs" / "mfq" / "s0" / "checkpoints" / "policy.pt"
    assert published.status(root, out) == "train"
    policy.parent.mkdir(parents=True)
    policy.write_bytes(b"")
    assert published.status(root, out) == "published" and published.status(root) == "train"
    by = rep.print_plan(runs, root, "plan", out)
    assert by["published"] == [published] and len(by["train"]) == 3
    assert "skip (published)" in capsys.readouterr().out
    cmds = [" ".join(c) for c in rep.hydra_commands(runs, root, "joblib", 2, [], out)]
    assert [c.split(" env=battle ")[1].split(" logger=")[0] for c in cmds] == [
        "algo=gamfq seed=0,1",
        "algo=mfq seed=1",  # mfq s0 left out
    ]
    assert rep.hydra_commands([published], root, "joblib", 2, [], out) == []
    _fake(published, root, "last.pt")  # a cut retraining here resumes
    assert published.status(root, out) == "resume"
    argv = ["train", "--task", "battle", "--algos", "mfq", "--seeds", "0", "--dry-run"]
    assert rep.main([*argv, "--root", str(tmp_path / "other"), "--out", str(out)]) == 0
    assert "0 finished + 1 published (skipped), 0 to resume, 0 to train" in capsys.readouterr().out
