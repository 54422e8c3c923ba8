"""``train.fixed_opponents``: one group played by a fixed team while the other learns."""

from __future__ import annotations

import pytest
import torch
from conftest import compose_config, tiny

from gamfq_trl.envs import make_env
from gamfq_trl.evaluation.opponents import ChaserPolicy, ScriptedPolicy
from gamfq_trl.evaluation.runs import RunError
from gamfq_trl.training import train
from gamfq_trl.training.episode_stats import read_episode_log
from gamfq_trl.training.fixed_opponents import (
    FixedMixture,
    GreedyPolicy,
    fixed_opponent_policies,
)
from gamfq_trl.training.pool_from import pool_members
from gamfq_trl.training.train import SelfPlayTraining

SMALL = ["algo.hidden=16", "algo.gat_hidden=16", "train.eval_every=0"]


def _params(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def test_fixed_group_plays_the_fixed_team_and_does_not_learn(tmp_path):
    cfg = compose_config(
        [*tiny("predator_prey"), *SMALL, "+train.fixed_opponents.predator=scripted"]
    )
    run = SelfPlayTraining(cfg, tmp_path / "run")
    assert isinstance(run.fixed["predator"], ScriptedPolicy)
    assert run.fixed["predator"] in list(run.collector.policy.modules())
    before = {g: _params(a.loss) for g, a in run.agents.items()}
    run.run()
    after = {g: _params(a.loss) for g, a in run.agents.items()}
    assert all(torch.equal(before["predator"][k], v) for k, v in after["predator"].items())
    assert any(not torch.equal(before["prey"][k], v) for k, v in after["prey"].items())
    assert len(run.buffers["predator"]) == 0 and len(run.buffers["prey"]) > 0
    records = read_episode_log(tmp_path / "run" / "episodes.jsonl")
    assert records and all("prey/loss" in r and "predator/loss" not in r for r in records)


def test_the_other_group_can_be_fixed_too(tmp_path):
    cfg = compose_config([*tiny("predator_prey"), *SMALL, "+train.fixed_opponents.prey=chaser"])
    run = SelfPlayTraining(cfg, tmp_path / "run")
    assert isinstance(run.fixed["prey"], ChaserPolicy) and set(run.fixed) == {"prey"}


def test_a_trained_run_can_be_the_fixed_team(tmp_path):
    train(compose_config([*tiny("predator_prey"), *SMALL]), tmp_path / "first")
    cfg = compose_config(
        [*tiny("predator_prey"), *SMALL, f"+train.fixed_opponents.predator={tmp_path / 'first'}"]
    )
    run = SelfPlayTraining(cfg, tmp_path / "run")
    fixed = run.fixed["predator"]
    assert isinstance(fixed, GreedyPolicy)
    final = tmp_path / "first" / "checkpoints" / "final.pt"
    want = pool_members([final], lambda: run._fresh_agents(torch.device("cpu")), *_ids(cfg))
    played = fixed.policy.state_dict()
    assert all(torch.equal(played[k], v) for k, v in want["predator"][0].items())
    own = run.agents["predator"].policy.state_dict()
    assert any(not torch.equal(own[k], v) for k, v in want["predator"][0].items())
    td = run.base_env.reset()
    first, second = fixed(td.clone()), fixed(td.clone())
    assert torch.equal(first["predator", "action"], second["predator", "action"])  # greedy
    run.run()
    assert len(run.buffers["predator"]) == 0 and len(run.buffers["prey"]) > 0


def test_a_list_is_a_mixture_drawn_per_batch(tmp_path):
    train(compose_config([*tiny("predator_prey"), *SMALL]), tmp_path / "first")
    members = f"[chaser,{tmp_path / 'first'}]"
    cfg = compose_config(
        [
            *tiny("predator_prey"),
            *SMALL,
            "train.episodes=6",
            f"+train.fixed_opponents.predator={members}",
        ]
    )
    run = SelfPlayTraining(cfg, tmp_path / "run")
    mix = run.fixed["predator"]
    assert isinstance(mix, FixedMixture) and mix.out_keys == [("predator", "action")]
    assert isinstance(mix.members[0], ChaserPolicy) and isinstance(mix.members[1], GreedyPolicy)
    td = run.base_env.reset()
    actions = []
    for i in range(2):
        mix.current = i
        actions.append(mix(td.clone())["predator", "action"])
    expected = mix.members[0](td.clone())["predator", "action"]
    assert torch.equal(actions[0], expected)  # member 0 plays when drawn
    assert set(mix(td.clone()).keys(True)) == set(td.keys(True)) | {("predator", "action")}
    drawn = []
    original = mix.draw
    mix.draw = lambda: drawn.append(original()) or drawn[-1]  # type: ignore[method-assign]
    run.run()
    assert len(drawn) >= 2 and set(drawn) <= {0, 1}
    assert len(run.buffers["predator"]) == 0 and len(run.buffers["prey"]) > 0


def test_loading_a_trained_partner_leaves_the_random_stream_alone(tmp_path):
    train(compose_config([*tiny("predator_prey"), *SMALL]), tmp_path / "first")
    env = make_env("predator_prey", n_predator=4, n_prey=4, map_size=16, seed=0)
    before = torch.get_rng_state()
    fixed_opponent_policies(env, {"predator": str(tmp_path / "first")})
    assert torch.equal(torch.get_rng_state(), before)


def test_a_run_of_another_task_is_a_one_line_error(tmp_path):
    train(compose_config([*tiny("battle"), *SMALL]), tmp_path / "battle")
    cfg = compose_config(
        [*tiny("predator_prey"), *SMALL, f"+train.fixed_opponents.predator={tmp_path / 'battle'}"]
    )
    with pytest.raises(RunError, match="task 'battle', not predator_prey") as err:
        SelfPlayTraining(cfg, tmp_path / "run")
    assert "\n" not in str(err.value)


def _ids(cfg) -> tuple[str, str]:
    return cfg.env.task, cfg.algo.name


@pytest.mark.parametrize(
    ("task", "overrides", "pattern"),
    [
        ("predator_prey", ["+train.fixed_opponents.wolf=scripted"], r"names \['wolf'\]"),
        (
            "predator_prey",
            ["+train.fixed_opponents.prey=bot"],
            r"prey='bot' is neither a fixed team",
        ),
        ("predator_prey", ["+train.fixed_opponents.prey=[chaser,bot]"], r"prey='bot' is neither"),
        ("predator_prey", ["+train.fixed_opponents.prey=[]"], r"prey is an empty list"),
        (
            "predator_prey",
            ["+train.fixed_opponents.prey=random", "+train.fixed_opponents.predator=random"],
            r"fixes every group",
        ),
        (
            "battle",
            ["train.shared_network=true", "+train.fixed_opponents.red=scripted"],
            r"train.shared_network=false",
        ),
        (
            "predator_prey",
            ["+train.fixed_opponents.prey=scripted", "train.opponent_pool=2"],
            r"opponent pool",
        ),
    ],
)
def test_bad_fixed_opponents_are_one_line_errors(tmp_path, task, overrides, pattern):
    cfg = compose_config([*tiny(task), *SMALL, *overrides])
    with pytest.raises(ValueError, match=pattern) as err:
        SelfPlayTraining(cfg, tmp_path / "run")
    assert "\n" not in str(err.value)
    assert not (tmp_path / "run").exists()
