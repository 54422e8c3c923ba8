"""n-step replay transitions (``train.n_step``): returns, terminal flags, bootstrap states and
discounts against hand computations, and the option end to end."""

from __future__ import annotations

import pytest
import torch
from conftest import TINY, compose_config
from tensordict import TensorDict

from gamfq_trl.training import train
from gamfq_trl.training.episode_stats import read_episode_log
from gamfq_trl.training.nstep import n_step_transitions

G = 0.5


def _batch() -> TensorDict:
    """One world, 6 steps, 2 agents: the episode ends after step 2 (a truncation), agent 1
    dies at step 4. Observations hold their step index so the bootstrap state can be read."""
    T = 6
    reward = torch.tensor([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0], [5.0, 50.0],
                           [6.0, 0.0]]).reshape(1, T, 2, 1)  # fmt: skip
    term = torch.zeros(1, T, 2, 1, dtype=torch.bool)
    term[0, 4, 1] = True
    done = torch.zeros(1, T, 1, dtype=torch.bool)
    done[0, 2] = True
    obs = torch.arange(T, dtype=torch.float32).reshape(1, T, 1, 1).expand(1, T, 2, 1)
    return TensorDict(
        {
            "red": {"observation": obs.clone()},
            "next": {
                "done": done,
                "red": {"observation": obs + 1, "reward": reward, "terminated": term},
            },
        },
        [1, T],
    )


def test_three_step_returns_stop_at_episode_end_and_death():
    out = n_step_transitions(_batch(), ["red"], 3, G)
    r = out["next", "red", "reward"][0, :, :, 0]
    # t=0: steps 0..2 (episode ends after 2); t=1: 1..2; t=2: 2 only
    assert r[0].tolist() == [1 + G * 2 + G**2 * 3, 10 + G * 20 + G**2 * 30]
    assert r[1].tolist() == [2 + G * 3, 20 + G * 30]
    assert r[2].tolist() == [3, 30]
    # t=3: steps 3..5, agent 1 dies at 4: its sum stops there and it is terminal
    assert r[3].tolist() == [4 + G * 5 + G**2 * 6, 40 + G * 50]
    term = out["next", "red", "terminated"][0, :, :, 0]
    assert term[3].tolist() == [False, True] and not term[:3].any()
    # bootstrap state: the "next" observation of the window's last step
    nxt = out["next", "red", "observation"][0, :, 0, 0]
    assert nxt.tolist() == [3, 3, 3, 6, 6, 6]
    disc = out["next", "red", "discount"][0, :, 0, 0]
    assert disc.tolist() == [G**3, G**2, G, G**3, G**2, G]  # cut by the batch end at 4, 5
    # the root entries stay those of step t
    assert out["red", "observation"][0, :, 0, 0].tolist() == list(range(6))


def test_one_step_is_the_plain_transition():
    batch = _batch()
    out = n_step_transitions(batch, ["red"], 1, G)
    torch.testing.assert_close(out["next", "red", "reward"], batch["next", "red", "reward"])
    assert torch.equal(out["next", "red", "terminated"], batch["next", "red", "terminated"])
    assert (out["next", "red", "discount"] == G).all()


def test_bad_n_is_refused():
    with pytest.raises(ValueError, match="n_step=0"):
        n_step_transitions(_batch(), ["red"], 0, G)


def test_n_step_option_trains_and_is_validated(tmp_path):
    train(compose_config([*TINY, "algo=mfq", "train.n_step=3"]), tmp_path / "run")
    rows = read_episode_log(tmp_path / "run" / "episodes.jsonl")
    assert len(rows) == 2 and rows[-1]["updates"] > 0
    with pytest.raises(ValueError, match="train.n_step=0"):
        train(compose_config([*TINY, "train.n_step=0"]), tmp_path / "bad")


def test_mfac_n_step_trains_and_train_n_step_is_refused_for_it(tmp_path):
    train(compose_config([*TINY, "algo=mfac", "algo.n_step=4"]), tmp_path / "run")
    rows = read_episode_log(tmp_path / "run" / "episodes.jsonl")
    assert len(rows) == 2 and rows[-1]["updates"] > 0
    with pytest.raises(ValueError, match=r"algo=mfac learns on-policy: set algo.n_step"):
        train(compose_config([*TINY, "algo=mfac", "train.n_step=3"]), tmp_path / "bad")
    with pytest.raises(ValueError, match=r"algo.n_step=0 is not allowed"):
        train(compose_config([*TINY, "algo=mfac", "algo.n_step=0"]), tmp_path / "bad2")


def test_mfac_learn_feeds_n_step_returns_to_the_loss(monkeypatch):
    """The on-policy update sees the n-step rewards and discounts of the fresh batch."""
    import importlib

    train_mod = importlib.import_module("gamfq_trl.training.train")

    seen = []

    class Agent:
        on_policy, n_step, shared_with = True, 3, None

    def fake_update(agents, td, counters):
        seen.append(td)
        return {}

    monkeypatch.setattr(train_mod, "update", fake_update)
    monkeypatch.setattr(train_mod, "log_updates", lambda results, counters: {})
    cfg = compose_config([*TINY, "algo=mfac", "train.batch_size=100"])
    batch = _batch()
    train_mod.learn({"red": Agent()}, batch, {}, cfg, {}, ["red"])
    (td,) = seen
    expected = n_step_transitions(batch, ["red"], 3, float(cfg.algo.gamma)).reshape(-1)
    order = td["red", "observation"][:, 0, 0].long()  # the update's shuffled order
    torch.testing.assert_close(
        td["next", "red", "reward"], expected["next", "red", "reward"][order]
    )
    torch.testing.assert_close(
        td["next", "red", "discount"], expected["next", "red", "discount"][order]
    )


def test_mfac_loss_bootstraps_with_the_transition_discount():
    from tensordict.nn import TensorDictModule, TensorDictSequential

    from gamfq_trl.objectives import MeanFieldActorCriticLoss

    torch.manual_seed(0)
    net = TensorDictModule(torch.nn.Linear(6, 10), [("red", "observation")], [("red", "out")])
    split = TensorDictModule(
        lambda x: (x[..., :5], x[..., 5:]), [("red", "out")], [("red", "logits"), ("red", "q")]
    )

    def make(gamma):
        loss = MeanFieldActorCriticLoss(TensorDictSequential(net, split), gamma=gamma, group="red")
        loss.set_keys(action_value=("red", "q"))
        return loss

    td = TensorDict(
        {
            "red": {
                "observation": torch.randn(4, 3, 6),
                "action": torch.randint(5, (4, 3)),
                "mask": torch.ones(4, 3, dtype=torch.bool),
            },
            "next": {
                "red": {
                    "observation": torch.randn(4, 3, 6),
                    "reward": torch.randn(4, 3, 1),
                    "terminated": torch.zeros(4, 3, 1, dtype=torch.bool),
                }
            },
        },
        [4],
    )
    plain = make(0.9)(td)["loss_critic"]
    with_disc = td.clone()
    with_disc["next", "red", "discount"] = torch.full((4, 3, 1), 0.9)
    torch.testing.assert_close(make(0.9)(with_disc)["loss_critic"], plain)
    with_disc["next", "red", "discount"] = torch.zeros(4, 3, 1)  # no bootstrap: like gamma 0
    torch.testing.assert_close(make(0.9)(with_disc)["loss_critic"], make(0.0)(td)["loss_critic"])
    assert not torch.allclose(plain, make(0.0)(td)["loss_critic"])
