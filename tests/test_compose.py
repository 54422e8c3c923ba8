"""``scripts/compose_team.py``: one team from the groups of several runs."""

from __future__ import annotations

import pytest
import torch
from conftest import compose_config, load_script, tiny

from gamfq_trl.evaluation.compose import compose_team, parse_group_sources
from gamfq_trl.evaluation.runs import RunError, load_run
from gamfq_trl.training import train

SMALL = ["algo.hidden=16", "algo.gat_hidden=16", "train.eval_every=0"]


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    """Two tiny predator-prey runs of different seeds (their networks differ)."""
    root = tmp_path_factory.mktemp("compose")
    for seed in (0, 1):
        train(compose_config([*tiny("predator_prey"), *SMALL, f"seed={seed}"]), root / f"s{seed}")
    return root


def _weights(run, group: str) -> dict[str, torch.Tensor]:
    return run.agents[group].loss.state_dict()


def test_the_composed_team_plays_each_group_from_its_run(two_runs, tmp_path):
    out = compose_team({"predator": two_runs / "s0", "prey": two_runs / "s1"}, tmp_path / "team")
    assert out == tmp_path / "team" / "checkpoints" / "final.pt"
    team, a, b = (load_run(p) for p in (tmp_path / "team", two_runs / "s0", two_runs / "s1"))
    for group, source, other in (("predator", a, b), ("prey", b, a)):
        got, want, not_want = _weights(team, group), _weights(source, group), _weights(other, group)
        assert all(torch.equal(got[k], v) for k, v in want.items())
        assert any(not torch.equal(got[k], v) for k, v in not_want.items())
    state = torch.load(out, weights_only=False)
    assert set(state["composed_from"]) == {"predator", "prey"}
    assert "s1" in state["composed_from"]["prey"]


def test_every_group_must_be_named_once(two_runs, tmp_path):
    with pytest.raises(RunError, match="missing: \\['prey'\\]"):
        compose_team({"predator": two_runs / "s0"}, tmp_path / "team")
    with pytest.raises(RunError, match="unknown: \\['red'\\]"):
        compose_team(
            {"predator": two_runs / "s0", "prey": two_runs / "s1", "red": two_runs / "s1"},
            tmp_path / "team",
        )
    with pytest.raises(RunError, match="named twice"):
        parse_group_sources(["prey=a", "prey=b"])
    with pytest.raises(RunError, match="GROUP=RUN"):
        parse_group_sources(["prey"])
    assert not (tmp_path / "team").exists()


def test_runs_whose_networks_differ_do_not_compose(two_runs, tmp_path):
    wide = [*tiny("predator_prey"), *SMALL, "algo.hidden=8"]
    train(compose_config(wide), tmp_path / "wide")
    with pytest.raises(RunError, match="differ in algo.hidden"):
        compose_team({"predator": two_runs / "s0", "prey": tmp_path / "wide"}, tmp_path / "team")
    train(compose_config([*tiny("battle"), *SMALL]), tmp_path / "battle")
    with pytest.raises(RunError, match="compose runs of one task"):
        compose_team({"predator": two_runs / "s0", "prey": tmp_path / "battle"}, tmp_path / "t2")


def test_the_script_exits_2_on_bad_input_and_never_overwrites(two_runs, tmp_path, capsys):
    script = load_script("compose_team")
    team = tmp_path / "team"
    assert script.main([str(team), f"predator={two_runs / 's0'}", f"prey={two_runs / 's1'}"]) == 0
    before = (team / "checkpoints" / "final.pt").stat().st_mtime_ns
    assert script.main([str(team), f"predator={two_runs / 's1'}", f"prey={two_runs / 's0'}"]) == 2
    assert "exists" in capsys.readouterr().err
    assert (team / "checkpoints" / "final.pt").stat().st_mtime_ns == before
    assert script.main([str(tmp_path / "x"), "predator=/no/such/run", "prey=/no"]) == 2
