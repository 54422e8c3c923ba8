"""``train.init_from``: a run starting from another run's networks (battle -> Battle-Gathering
with the food's view channels given zero weights)."""

from __future__ import annotations

import pytest
import torch
from conftest import TINY, compose_config
from tensordict.nn import set_interaction_type

from gamfq_trl.algorithms import build_agent
from gamfq_trl.envs import make_env
from gamfq_trl.training import read_checkpoint, train
from gamfq_trl.training.train import algo_options, env_options
from gamfq_trl.training.warm_start import init_from_checkpoint, resolve_init_checkpoint, widen

NETS = ["algo.hidden=16", "algo.gat_hidden=16"]
BG = ["env=battle_gathering", "env.map_size=28"]


@pytest.fixture(scope="module")
def battle_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("ws") / "battle"
    train(compose_config([*TINY, *NETS]), run_dir)
    return run_dir


def _agent(overrides: list[str], group: str = "red"):
    cfg = compose_config([*TINY, *NETS, *overrides])
    env = make_env(**env_options(cfg))
    return cfg, env, build_agent(cfg.algo.name, env, group, algo_options(cfg))


def test_widen_appends_zero_columns_and_rejects_other_shapes():
    saved = torch.arange(6.0).reshape(2, 3)
    out = widen(saved, torch.Size([2, 5]), "w")
    assert torch.equal(out[:, :3], saved) and not out[:, 3:].any()
    assert widen(saved, torch.Size([2, 3]), "w") is saved
    with pytest.raises(ValueError, match=r"parameter w has shape \(2, 3\).*\(4, 3\)"):
        widen(saved, torch.Size([4, 3]), "w")
    with pytest.raises(ValueError, match="parameter b"):
        widen(torch.zeros(3), torch.Size([5]), "b")


def test_battle_weights_play_battle_gathering_as_on_the_shared_channels(battle_run):
    """After the warm start the Battle-Gathering network's Q values on a real view equal the
    battle network's on the same view without the food channels: the food starts ignored."""
    _, env, agent = _agent(BG)
    info = init_from_checkpoint(battle_run, {"red": agent}, "gamfq")
    assert info["task"] == "battle"
    assert any("conv" in name for name in info["widened"])
    _, _, source = _agent([])
    source.loss.load_state_dict(read_checkpoint(info["checkpoint"])["groups"]["red"]["loss"])

    td = env.reset()
    view = td.get(("red", "view"))
    n_battle = view.shape[-3] - 3  # the food group's presence, hp and minimap come last
    td.set(("red", "view"), view + torch.rand_like(view))  # food channels non-zero everywhere
    narrow = td.clone()
    narrow.set(("red", "view"), td.get(("red", "view"))[..., :n_battle, :, :].clone())
    with set_interaction_type("deterministic"), torch.no_grad():
        torch.manual_seed(0)
        q_bg = agent.value_network(td.clone()).get(("red", "action_value"))
        torch.manual_seed(0)
        q_battle = source.value_network(narrow).get(("red", "action_value"))
    torch.testing.assert_close(q_bg, q_battle)


def test_training_from_a_battle_run_starts_from_its_weights(battle_run, tmp_path, capsys):
    cfg = compose_config([*TINY, *NETS, *BG, "train.episodes=1", f"train.init_from={battle_run}"])
    train(cfg, tmp_path / "bg")
    assert "warm start: networks of" in capsys.readouterr().err
    saved = read_checkpoint(battle_run / "checkpoints" / "final.pt")["groups"]["red"]["loss"]
    cold = compose_config([*TINY, *NETS, *BG, "train.episodes=1"])
    train(cold, tmp_path / "cold")
    key = "q_network_params.module.q_head.module.net.2.weight"
    warm_w = read_checkpoint(tmp_path / "bg/checkpoints/final.pt")["groups"]["red"]["loss"][key]
    cold_w = read_checkpoint(tmp_path / "cold/checkpoints/final.pt")["groups"]["red"]["loss"][key]
    # a few updates move the weights a little: the warm run stays near its source
    assert (warm_w - saved[key]).abs().max() < (cold_w - saved[key]).abs().max()


def test_init_from_other_algorithm_or_missing_path_errors(battle_run, tmp_path):
    cfg = compose_config([*TINY, "algo=mfq", "algo.hidden=16"])
    agent = build_agent("mfq", make_env(**env_options(cfg)), "red", algo_options(cfg))
    with pytest.raises(ValueError, match="trained with algo=gamfq, this run is algo=mfq"):
        init_from_checkpoint(battle_run, {"red": agent}, "mfq")
    with pytest.raises(FileNotFoundError, match="train.init_from=.*nothing: no checkpoint"):
        resolve_init_checkpoint(tmp_path / "nothing")
    cfg = compose_config([*TINY, *NETS, f"train.init_from={tmp_path / 'nothing'}"])
    with pytest.raises(FileNotFoundError, match="no checkpoint there"):
        train(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()  # failed before writing anything


def test_init_from_other_network_size_names_the_parameter(battle_run):
    cfg = compose_config([*TINY, "algo.hidden=32", "algo.gat_hidden=16"])
    env = make_env(**env_options(cfg))
    agent = build_agent("gamfq", env, "red", algo_options(cfg))
    with pytest.raises(ValueError, match="parameter .* has shape"):
        init_from_checkpoint(battle_run, {"red": agent}, "gamfq")
