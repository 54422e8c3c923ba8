"""``scripts/pp_two_phase.py``: phase-1 population, phase-2 responses, one composed team."""

from __future__ import annotations

import pytest
import torch
from conftest import load_script, tiny

from gamfq_trl.evaluation.runs import load_run

SMALL = ["algo.hidden=16", "algo.gat_hidden=16"]


def test_two_phases_train_against_the_other_groups_lineages_and_compose(tmp_path):
    script = load_script("pp_two_phase")
    argv = ["--root", str(tmp_path), "--lineages", "2", "--turn", "1"]
    argv += ["--phase1-episodes", "2", "--phase2-episodes", "2", "--jobs", "2"]
    argv += ["--", *tiny("predator_prey"), *SMALL]
    assert script.main(argv) == 0
    phase1 = tmp_path / "phase1_s0" / "checkpoints"
    assert (phase1 / "final.pt").is_file() and (phase1 / "lineage1.pt").is_file()
    for learner, other in (("prey", "predator"), ("predator", "prey")):
        state = torch.load(
            tmp_path / f"{learner}_s0" / "checkpoints" / "final.pt", weights_only=False
        )
        mix = state["config"]["train"]["fixed_opponents"][other]
        assert mix == [str(phase1 / "final.pt"), str(phase1 / "lineage1.pt")]
    team = load_run(tmp_path / "team_s0")
    for group in ("predator", "prey"):
        want = load_run(tmp_path / f"{group}_s0").agents[group].loss.state_dict()
        got = team.agents[group].loss.state_dict()
        assert all(torch.equal(got[k], v) for k, v in want.items())
    stamp = (tmp_path / "prey_s0" / "checkpoints" / "final.pt").stat().st_mtime_ns
    assert script.main(argv) == 0  # finished runs are skipped, not retrained
    assert (tmp_path / "prey_s0" / "checkpoints" / "final.pt").stat().st_mtime_ns == stamp


@pytest.mark.parametrize("bad", [["--jobs", "3"], ["--lineages", "1"], ["--turn", "0"]])
def test_bad_options_fail_before_training(tmp_path, bad):
    script = load_script("pp_two_phase")
    with pytest.raises(SystemExit) as exit_:
        script.main(["--root", str(tmp_path), *bad])
    assert exit_.value.code == 2 and not any(tmp_path.iterdir())


def test_dry_run_prints_the_three_commands(tmp_path, capsys):
    script = load_script("pp_two_phase")
    assert script.main(["--root", str(tmp_path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "train.population=3" in out and "train.alternate_every=300" in out
    assert "+train.fixed_opponents.predator=[" in out and "+train.fixed_opponents.prey=[" in out
    assert not any(tmp_path.iterdir())


def test_seed_and_task_overrides_are_taken_not_duplicated(tmp_path, capsys):
    script = load_script("pp_two_phase")
    argv = ["--root", str(tmp_path), "--dry-run", "--", "env=predator_prey", "seed=3", "algo=mfq"]
    assert script.main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and "phase1_s3" in lines[0] and "team_s3" in lines[3]
    for line in lines[:3]:
        assert line.count("env=predator_prey") == 1 and line.count("seed=") == 1
        assert "seed=3" in line and "algo=mfq" in line


@pytest.mark.parametrize(
    ("bad", "says"),
    [
        (["--", "env=battle"], "trains predator_prey only"),
        (["--seed", "1", "--", "seed=2"], "contradicts --seed 1"),
        (["--", "seed=x"], "must be an integer"),
        (["--", "hydra.run.dir=/tmp/elsewhere"], "use --root"),
    ],
)
def test_overrides_the_recipe_sets_itself_fail_in_one_line(tmp_path, capsys, bad, says):
    script = load_script("pp_two_phase")
    with pytest.raises(SystemExit) as exit_:
        script.main(["--root", str(tmp_path), *bad])
    assert exit_.value.code == 2 and says in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("bad", "says"),
    [
        ("algo=pomfq", "algo=pomfq carries state"),
        ("algo.recurrent=true", "carries state"),
        ("algo.lr=abc", "algo.lr"),
        ("env.map_size=-3", "map_size=-3"),
    ],
)
def test_what_phase_two_could_not_train_fails_before_phase_one(tmp_path, capsys, bad, says):
    script = load_script("pp_two_phase")
    assert script.main(["--root", str(tmp_path), "--", bad]) == 2
    assert says in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_a_logger_given_after_the_dash_dash_wins_over_the_runners_default(tmp_path, capsys):
    script = load_script("pp_two_phase")
    assert script.main(["--root", str(tmp_path), "--dry-run", "--", "logger=csv"]) == 0
    for line in capsys.readouterr().out.splitlines()[:3]:
        assert "logger=csv" in line and "logger=none" not in line
        assert "train.threads=1" in line and "train.eval_every=0" in line
