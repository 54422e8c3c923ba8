"""``train.team_reward``: each agent's learning reward mixed with its team's mean reward."""

from __future__ import annotations

import pytest
import torch
from conftest import TINY, compose_config
from tensordict import TensorDict

from gamfq_trl.training import read_checkpoint, train
from gamfq_trl.training.team_reward import mix_team_reward


def _batch(reward: torch.Tensor, mask: torch.Tensor) -> TensorDict:
    return TensorDict({"red": {"mask": mask}, "next": {"red": {"reward": reward}}}, [1])


def test_mix_uses_the_mean_over_alive_teammates():
    reward = torch.tensor([[[1.0], [3.0], [100.0]]])  # [B=1, n=3, 1]; agent 2 was dead
    mask = torch.tensor([[True, True, False]])
    td = _batch(reward, mask)
    out = mix_team_reward(td, ["red"], 0.5)
    # team mean over the alive agents is 2: r' = 0.5 r + 0.5 * 2
    torch.testing.assert_close(out["next", "red", "reward"][0, :2, 0], torch.tensor([1.5, 2.5]))
    assert td["next", "red", "reward"] is reward  # the input batch is untouched
    assert mix_team_reward(td, ["red"], 0.0) is td
    with pytest.raises(ValueError, match=r"train.team_reward=1.5 must be in \[0, 1\]"):
        mix_team_reward(td, ["red"], 1.5)


@pytest.mark.parametrize("beta", [0.0, 1.0])
def test_the_replay_buffer_holds_the_mixed_rewards(tmp_path, beta):
    over = ["algo=mfq", "algo.hidden=16", "train.shared_network=false", "train.episodes=1"]
    train(compose_config([*TINY, *over, f"train.team_reward={beta}"]), tmp_path / "run")
    state = read_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    stored = state["run"]["buffers"]["red"]["_storage"]["_storage"]
    n = int(state["run"]["buffers"]["red"]["_storage"]["_len"])
    reward = stored["next.red.reward"][:n, :, 0]
    alive = stored["red.mask"][:n]
    spread = [float(r[a].max() - r[a].min()) for r, a in zip(reward, alive, strict=True) if a.any()]
    if beta == 1.0:  # every alive agent learns from the same (team mean) reward
        assert max(spread) == pytest.approx(0.0, abs=1e-6)
    else:  # individual rewards differ between agents (attacks, hits) on some steps
        assert max(spread) > 0.01


def test_bad_team_reward_is_one_line_error(tmp_path):
    with pytest.raises(ValueError, match=r"train.team_reward=-0.1 must be in \[0, 1\]"):
        train(compose_config([*TINY, "train.team_reward=-0.1"]), tmp_path / "run")
