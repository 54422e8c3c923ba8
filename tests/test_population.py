"""``train.population``: several self-play lineages per group, one per group drawn per batch."""

from __future__ import annotations

import json
import signal

import pytest
import torch
from conftest import compose_config, tiny
from test_resume import rows, signal_at

from gamfq_trl.evaluation.runs import load_run
from gamfq_trl.training import read_checkpoint, train
from gamfq_trl.training.run_state import TrainingInterrupted
from gamfq_trl.training.train import SelfPlayTraining

# 20-step episodes in 7-step batches: lineages switch mid-episode, as in a real run
POP = [
    *tiny("predator_prey"),
    "algo.hidden=16",
    "algo.gat_hidden=16",
    "train.eval_every=0",
    "train.steps_per_batch=7",
    "train.checkpoint_every=0",
    "train.episodes=6",
    "train.population=2",
]


def _params(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def _moved(before: dict[str, torch.Tensor], module: torch.nn.Module) -> bool:
    return any(not torch.equal(before[k], v) for k, v in module.state_dict().items())


def test_every_lineage_plays_learns_and_is_saved(tmp_path):
    run = SelfPlayTraining(compose_config(POP), tmp_path / "run")
    lineages = run.population.lineages
    assert len(lineages) == 2 and run.agents == lineages[0]  # lineage 0 plays first
    first = {(k, g): _params(a.loss) for k, m in enumerate(lineages) for g, a in m.items()}
    # built one after the other from the run's seed: different starting weights
    assert _moved(first[(0, "prey")], lineages[1]["prey"].loss)
    run.run()
    records = [json.loads(line) for line in (tmp_path / "run" / "episodes.jsonl").open()]
    drawn = {(r[f"{g}/lineage"], g) for r in records for g in ("predator", "prey")}
    assert drawn == {(k, g) for k in (0, 1) for g in ("predator", "prey")}
    for (k, g), before in first.items():
        assert _moved(before, lineages[k][g].loss), f"lineage {k} of {g} did not learn"
    # every collected world step went to the buffer of exactly one lineage per group
    steps = run.counters["env_steps"]
    for g in ("predator", "prey"):
        assert sum(len(run.population.buffers[k][g]) for k in (0, 1)) == steps
    # final.pt holds lineage 0, lineage1.pt lineage 1, each loadable as a run's side
    ckpt = tmp_path / "run" / "checkpoints"
    final, other = read_checkpoint(ckpt / "final.pt"), read_checkpoint(ckpt / "lineage1.pt")
    for state, members in ((final, lineages[0]), (other, lineages[1])):
        saved = state["groups"]["prey"]["loss"]
        assert all(torch.equal(saved[k], v) for k, v in members["prey"].loss.state_dict().items())
    assert load_run(tmp_path / "run", which="lineage1").which == "lineage1"


def test_one_lineage_draws_nothing_and_logs_no_lineage(tmp_path):
    opts = [o for o in POP if "population" not in o]
    run = SelfPlayTraining(compose_config(opts), tmp_path / "run")
    state = run.population.rng.getstate()
    run.run()
    assert run.population.rng.getstate() == state  # N = 1: the draw stream is never used
    assert not list((tmp_path / "run" / "checkpoints").glob("lineage*.pt"))
    assert all("prey/lineage" not in r for r in rows(tmp_path / "run"))


def test_a_population_run_resumes_exactly(tmp_path, monkeypatch):
    train(compose_config(POP), tmp_path / "full")
    signal_at(monkeypatch, 3, signal.SIGTERM)
    with pytest.raises(TrainingInterrupted):
        train(compose_config(POP), tmp_path / "cut")
    monkeypatch.undo()
    state = read_checkpoint(tmp_path / "cut" / "checkpoints" / "last.pt")
    assert len(state["lineages"]) == 1 and "prey@1" in state["run"]["buffers"]
    train(compose_config([*POP, f"train.resume={tmp_path / 'cut'}"]), tmp_path / "ignored")
    assert rows(tmp_path / "cut") == rows(tmp_path / "full")
    with pytest.raises(ValueError, match="train.population=2 lineages, this run asks for 3"):
        train(
            compose_config([*POP, "train.population=3", f"train.resume={tmp_path / 'cut'}"]),
            tmp_path / "ignored",
        )


@pytest.mark.parametrize(
    "extra, message",
    [
        (["train.population=0"], "train.population=0 must be >= 1"),
        (["env=battle", "train.shared_network=true"], "a network shared by both groups"),
        (["train.opponent_pool=2"], "an opponent pool"),
        (["+train.fixed_opponents.predator=scripted"], "fixed opponents"),
    ],
    ids=["zero", "shared-network", "pool", "fixed"],
)
def test_options_a_population_cannot_combine_with_fail_fast(tmp_path, extra, message):
    opts = [*POP, *extra]
    if "env=battle" in extra:
        opts = [*tiny("battle"), *[o for o in POP if o.startswith("train.")], *extra]
    with pytest.raises(ValueError, match=message):
        train(compose_config(opts), tmp_path / "run")
    assert not (tmp_path / "run").exists()  # before anything is written


# train.alternate_every: the groups take turns to learn
ALT = [o for o in POP if "population" not in o]


def test_only_the_group_whose_turn_it_is_learns(tmp_path):
    run = SelfPlayTraining(compose_config([*ALT, "train.alternate_every=100"]), tmp_path / "a")
    before = {g: _params(a.loss) for g, a in run.agents.items()}
    run.run()  # 6 episodes: all in the predators' first turn
    assert _moved(before["predator"], run.agents["predator"].loss)
    assert not _moved(before["prey"], run.agents["prey"].loss)
    assert len(run.buffers["prey"]) == 0 and len(run.buffers["predator"]) > 0
    assert {r["learning_group"] for r in rows(tmp_path / "a")} == {"predator"}


def test_turns_alternate_and_combine_with_a_population(tmp_path):
    opts = [*POP, "train.alternate_every=2", "train.episodes=8"]
    run = SelfPlayTraining(compose_config(opts), tmp_path / "b")
    run.run()
    records = rows(tmp_path / "b")
    assert {r["learning_group"] for r in records} == {"predator", "prey"}
    # a batch's turn is set by the episodes done before it: predators from 0, 4, ...
    steps = run.counters["env_steps"]
    learned = {g: sum(len(b[g]) for b in run.population.buffers) for g in ("predator", "prey")}
    assert 0 < learned["predator"] < steps and 0 < learned["prey"] < steps
    assert learned["predator"] + learned["prey"] == steps  # each batch: one group's turn


@pytest.mark.parametrize(
    "extra, message",
    [
        (["train.alternate_every=-1"], "train.alternate_every=-1 must be >= 0"),
        (["train.alternate_every=5", "train.opponent_pool=2"], "an opponent pool"),
        (["train.alternate_every=5", "+train.fixed_opponents.prey=chaser"], "fixed opponents"),
    ],
    ids=["negative", "pool", "fixed"],
)
def test_bad_alternation_fails_fast(tmp_path, extra, message):
    with pytest.raises(ValueError, match=message):
        train(compose_config([*ALT, *extra]), tmp_path / "run")
    assert not (tmp_path / "run").exists()
