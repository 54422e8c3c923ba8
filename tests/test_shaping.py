"""``train.flee_shaping`` / ``train.chase_shaping``: potential-based distance shaping."""

from __future__ import annotations

import pytest
import torch
from conftest import compose_config, tiny
from tensordict import TensorDict

from gamfq_trl.envs.tasks import make_task
from gamfq_trl.training import read_checkpoint, train
from gamfq_trl.training.shaping import distance_shaping, shaping_roles

PP = make_task("predator_prey", n_predator=1, n_prey=2)  # 2x2 predators, R: 7 / 6


def _root(prey_pos, prey_mask, pred_pos, pred_mask) -> TensorDict:
    return TensorDict(
        {
            "prey": {"position": torch.tensor([prey_pos]), "mask": torch.tensor([prey_mask])},
            "predator": {"position": torch.tensor([pred_pos]), "mask": torch.tensor([pred_mask])},
        },
        [1],
    )


def _batch(before: TensorDict, after: TensorDict) -> TensorDict:
    nxt = after.clone()
    for g, n in (("prey", 2), ("predator", 1)):
        nxt.set((g, "reward"), torch.zeros(1, n, 1))
    before.set("next", nxt)
    return before


def test_prey_are_paid_for_distance_and_predators_for_closing_in():
    # predator block at (10, 10)-(11, 11); prey 0 steps from gap 2 to gap 5, prey 1 from 5 to 2
    before = _root([[13, 10], [16, 10]], [True, True], [[10, 10]], [True])
    after = _root([[16, 10], [13, 10]], [True, True], [[10, 10]], [True])
    gamma = 0.9
    out = distance_shaping(_batch(before, after), PP, shaping_roles(PP, flee=0.6, chase=0.0), gamma)
    # Phi = 0.6 * scale (prey: max(|-1|, |-0.5|, 1) = 1) * min(d, 6) / 6
    want = torch.tensor([0.6 * (gamma * 5 - 2) / 6, 0.6 * (gamma * 2 - 5) / 6])
    torch.testing.assert_close(out["next", "prey", "reward"][0, :, 0], want)
    assert (out["next", "predator", "reward"] == 0).all()  # chase 0: untouched
    assert (before["next", "prey", "reward"] == 0).all()  # the input batch is untouched

    # the predator: nearest prey at gap 2 before and after -> Phi = -c * 100 * 2/7 both times
    out = distance_shaping(
        _batch(before, after), PP, shaping_roles(PP, flee=0.0, chase=0.01), gamma
    )
    phi = -0.01 * 100 * 2 / 7
    torch.testing.assert_close(
        out["next", "predator", "reward"][0, 0, 0], torch.tensor(gamma * phi - phi)
    )


def test_dying_never_pays_and_the_dead_are_not_shaped():
    # prey 0 is caught (dead at s'), prey 1 was already dead when acting
    before = _root([[13, 10], [-1, -1]], [True, False], [[10, 10]], [True])
    after = _root([[-1, -1], [-1, -1]], [False, False], [[10, 10]], [True])
    out = distance_shaping(_batch(before, after), PP, shaping_roles(PP, 0.6, 0.01), 0.9)
    prey = out["next", "prey", "reward"][0, :, 0]
    torch.testing.assert_close(prey, torch.tensor([-0.6 * 2 / 6, 0.0]))  # Phi(dead) = 0
    # the predators' last prey is gone: their best potential (0), a gain, not a loss
    assert out["next", "predator", "reward"][0, 0, 0] > 0


def test_bad_coefficients_are_one_line_errors():
    battle = make_task("battle")
    with pytest.raises(ValueError, match=r"train.flee_shaping=0.5 shapes prey.*'battle'"):
        shaping_roles(battle, 0.5, 0.0)
    with pytest.raises(ValueError, match=r"train.chase_shaping=-1.0 must be >= 0"):
        shaping_roles(PP, 0.0, -1.0)
    assert shaping_roles(battle, 0.0, 0.1) == {"red": -0.1, "blue": -0.1}
    assert shaping_roles(PP, 0.0, 0.0) == {}


def test_the_replay_buffer_holds_the_shaped_prey_rewards(tmp_path):
    over = ["algo=mfq", "algo.hidden=16", "train.episodes=1"]
    rewards = {}
    for coef in (0.0, 0.5):
        run = tmp_path / f"run{coef}"
        train(compose_config([*tiny("predator_prey"), *over, f"train.flee_shaping={coef}"]), run)
        state = read_checkpoint(run / "checkpoints" / "last.pt")
        storage = state["run"]["buffers"]["prey"]["_storage"]
        n = int(storage["_len"])
        alive = storage["_storage"]["prey.mask"][:n]
        rewards[coef] = storage["_storage"]["next.prey.reward"][:n, :, 0][alive]
    # the same seeded rollout: unshaped prey rewards are only hits and deaths (<= 0),
    # shaped ones differ on most alive agent-steps and are positive where a prey got away
    assert (rewards[0.0] <= 0).all()
    assert (rewards[0.5] != rewards[0.0]).float().mean() > 0.5
    assert (rewards[0.5] > 0).any()


def test_flee_shaping_on_battle_fails_before_training(tmp_path):
    with pytest.raises(ValueError, match=r"train.flee_shaping=0.5 shapes prey"):
        train(compose_config([*tiny("battle"), "train.flee_shaping=0.5"]), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_the_distance_reward_pays_where_the_move_ends_and_not_for_dying():
    # prey 0 steps from gap 2 to gap 5, prey 1 is caught; the predator ends at gap 5 / 2
    before = _root([[13, 10], [16, 10]], [True, True], [[10, 10]], [True])
    after = _root([[16, 10], [-1, -1]], [True, False], [[10, 10]], [True])
    dense = shaping_roles(PP, flee=0.6, chase=0.01, kind="reward")
    out = distance_shaping(_batch(before, after), PP, {}, 0.9, dense)
    prey = out["next", "prey", "reward"][0, :, 0]
    torch.testing.assert_close(prey, torch.tensor([0.6 * 5 / 6, 0.0]))  # no -Phi(s)
    # the predator pays for its gap to the nearest living prey (5 of R = 7), scale 100
    pred = out["next", "predator", "reward"][0, 0, 0]
    torch.testing.assert_close(pred, torch.tensor(-0.01 * 100 * 5 / 7))
    # both kinds at once add up; neither: the batch itself
    both = distance_shaping(_batch(before, after), PP, shaping_roles(PP, 0.6, 0.0), 0.9, dense)
    shaped = distance_shaping(_batch(before, after), PP, shaping_roles(PP, 0.6, 0.0), 0.9)
    torch.testing.assert_close(
        both["next", "prey", "reward"],
        shaped["next", "prey", "reward"] + out["next", "prey", "reward"],
    )
    batch = _batch(before, after)
    assert distance_shaping(batch, PP, {}, 0.9, {}) is batch


def test_flee_reward_on_battle_and_negative_values_are_one_line_errors(tmp_path):
    with pytest.raises(ValueError, match=r"train.flee_reward=1.0 shapes prey.*'battle'"):
        train(compose_config([*tiny("battle"), "train.flee_reward=1.0"]), tmp_path / "run")
    assert not (tmp_path / "run").exists()
    with pytest.raises(ValueError, match=r"train.chase_reward=-0.1 must be >= 0"):
        shaping_roles(PP, 0.0, -0.1, kind="reward")


def test_the_replay_buffer_holds_the_distance_rewards(tmp_path):
    over = ["algo=mfq", "algo.hidden=16", "train.episodes=1", "train.flee_reward=0.5"]
    run = tmp_path / "run"
    train(compose_config([*tiny("predator_prey"), *over]), run)
    storage = read_checkpoint(run / "checkpoints" / "last.pt")["run"]["buffers"]["prey"]
    n = int(storage["_storage"]["_len"])
    alive = storage["_storage"]["_storage"]["prey.mask"][:n]
    rewards = storage["_storage"]["_storage"]["next.prey.reward"][:n, :, 0][alive]
    # the env pays an alive prey nothing unless it is hit (-1): the distance reward is positive
    assert (rewards > 0).float().mean() > 0.5 and (rewards <= 0.5).all()


def test_group_gamma_sets_one_groups_discount_and_rejects_what_cannot_work(tmp_path):
    from gamfq_trl.training.train import SelfPlayTraining

    over = ["algo=mfq", "algo.hidden=16", "train.episodes=1", "+algo.group_gamma.prey=0.5"]
    trainer = SelfPlayTraining(compose_config([*tiny("predator_prey"), *over]), tmp_path / "r")
    losses = {g: a.loss for g, a in trainer.agents.items()}
    assert float(losses["prey"].gamma) == 0.5 and float(losses["predator"].gamma) == 0.95
    assert trainer.discounts["prey"] == 0.5 and trainer.discounts["predator"] == 0.95
    with pytest.raises(ValueError, match=r"algo.group_gamma names \['red'\]"):
        train(compose_config([*tiny("predator_prey"), "+algo.group_gamma.red=0.5"]), tmp_path / "x")
    with pytest.raises(ValueError, match=r"train.n_step=3"):
        bad = ["+algo.group_gamma.prey=0.5", "train.n_step=3"]
        train(compose_config([*tiny("predator_prey"), *bad]), tmp_path / "y")
    with pytest.raises(ValueError, match=r"group_gamma.prey"):
        train(
            compose_config([*tiny("predator_prey"), "+algo.group_gamma.prey=1.5"]), tmp_path / "z"
        )
    assert not any((tmp_path / d).exists() for d in "xyz")


def test_group_epsilon_end_sets_one_groups_exploration_floor_and_rejects_what_cannot_work(
    tmp_path,
):
    from gamfq_trl.training.train import SelfPlayTraining

    over = ["algo=mfq", "algo.hidden=16", "train.episodes=1", "+algo.group_epsilon_end.prey=0.3"]
    trainer = SelfPlayTraining(compose_config([*tiny("predator_prey"), *over]), tmp_path / "r")
    trainer.counters["episodes"] = 10**6  # past the schedule: every group sits at its floor
    trainer.set_progress()
    eps = {g: a.selector.epsilon for g, a in trainer.agents.items()}
    assert eps["prey"] == pytest.approx(0.3) and eps["predator"] == pytest.approx(0.05)
    with pytest.raises(ValueError, match=r"algo.group_epsilon_end names \['red'\]"):
        bad = ["+algo.group_epsilon_end.red=0.3"]
        train(compose_config([*tiny("predator_prey"), *bad]), tmp_path / "x")
    with pytest.raises(ValueError, match=r"group_epsilon_end.prey"):
        bad = ["+algo.group_epsilon_end.prey=-0.1"]
        train(compose_config([*tiny("predator_prey"), *bad]), tmp_path / "y")
    with pytest.raises(ValueError, match=r"one selector plays for both"):
        bad = ["+algo.group_epsilon_end.red=0.3", "train.shared_network=true"]
        train(compose_config([*tiny("battle"), *bad]), tmp_path / "z")
    assert not any((tmp_path / d).exists() for d in "xyz")
