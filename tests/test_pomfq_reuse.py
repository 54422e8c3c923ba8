"""POMFQ's loss without redundant Dirichlet draws (``algo.resample_mean_action=false``): the
online pass on ``s`` reads the mean action the agents acted with, stored in the replay entry,
and the two passes on ``s'`` share one draw. The old behaviour (``true``) stays reachable and
the other algorithms are untouched."""

from __future__ import annotations

import signal

import pytest
import torch
from conftest import TINY, compose_config
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from test_resume import rows, signal_at
from torchrl.envs import Compose, TransformedEnv

from gamfq_trl.algorithms import ALGORITHMS, GroupAgent, build_agent
from gamfq_trl.envs import make_env
from gamfq_trl.evaluation.faceoff import faceoff
from gamfq_trl.modules import DirichletMeanAction, MeanActionAggregator, QHead
from gamfq_trl.objectives import MeanFieldDQNLoss
from gamfq_trl.objectives.mean_field_dqn import network_given
from gamfq_trl.training import train
from gamfq_trl.training.run_state import TrainingInterrupted
from gamfq_trl.training.train import SelfPlayTraining, extend_buffers, make_buffers

G = "red"
KEY = (G, "mean_action")
OPTIONS = {"hidden": 16, "dirichlet_samples": 10}
POMFQ_TINY = [*TINY, "algo=pomfq", "algo.hidden=16", "algo.dirichlet_samples=10"]


def tiny_env():
    return make_env("battle", n_red=4, n_blue=4, map_size=16, max_steps=20, seed=0)


def rollout(resample: bool, steps: int = 8) -> tuple[dict[str, GroupAgent], TensorDictBase]:
    """``steps`` acting steps of both POMFQ groups on the tiny battle."""
    base = tiny_env()
    torch.manual_seed(0)
    opts = {**OPTIONS, "resample_mean_action": resample}
    agents = {g: build_agent("pomfq", base, g, opts) for g in ("red", "blue")}
    env = TransformedEnv(base, Compose(*[p.clone() for a in agents.values() for p in a.primers]))
    policy = TensorDictSequential(*[a.policy for a in agents.values()])
    with torch.no_grad():
        td = env.rollout(steps, policy, break_when_any_done=False)
    return agents, td


def replay_entry(agent: GroupAgent, td: TensorDictBase) -> TensorDictBase:
    """What the replay keeps of a rollout: the keys the loss reads (as ``extend_buffers``)."""
    return td.reshape(-1).select(*agent.loss.in_keys, strict=False)


def loss_at(agent: GroupAgent, batch: TensorDictBase, seed: int = 7) -> torch.Tensor:
    torch.manual_seed(seed)
    return agent.loss(batch.clone())["loss"]


def test_config_field_reaches_the_loss():
    cfg = compose_config(POMFQ_TINY)
    assert cfg.algo.resample_mean_action is False  # the new default
    env = tiny_env()
    new = build_agent("pomfq", env, G, OPTIONS)
    old = build_agent("pomfq", env, G, {**OPTIONS, "resample_mean_action": True})
    assert new.loss.reuse_mean_action and not old.loss.reuse_mean_action
    assert KEY in new.loss.in_keys and KEY not in old.loss.in_keys
    # the acting policy still runs the Dirichlet module (only the loss skips it)
    assert isinstance(new.value_network.module["mean_action"], DirichletMeanAction)
    for name in sorted(set(ALGORITHMS) - {"pomfq"}):
        opts = {"hidden": 16, **({"gat_hidden": 16} if name == "gamfq" else {})}
        loss = build_agent(name, env, G, opts).loss
        assert not getattr(loss, "reuse_mean_action", False), name
        assert KEY not in loss.in_keys, name


def test_acting_is_the_same_with_either_option():
    _, new = rollout(resample=False)
    _, old = rollout(resample=True)
    for key in (KEY, (G, "action"), ("blue", "action"), ("next", G, "dirichlet_counts")):
        torch.testing.assert_close(new[key], old[key], rtol=0, atol=0)


def test_online_pass_reads_the_stored_mean_action_not_the_counts():
    agents, td = rollout(resample=False)
    agent = agents[G]
    batch = replay_entry(agent, td)
    base = loss_at(agent, batch)
    other_mean = batch.clone()
    other_mean.set(KEY, torch.full_like(batch.get(KEY), 1.0 / batch.get(KEY).shape[-1]))
    assert loss_at(agent, other_mean) != base
    other_counts = batch.clone()  # the counts on s only feed the mean action on s
    other_counts.set((G, "dirichlet_counts"), batch.get((G, "dirichlet_counts")) + 50.0)
    assert loss_at(agent, other_counts) == base
    # the old behaviour draws the mean action on s again from the counts
    old = build_agent("pomfq", tiny_env(), G, {**OPTIONS, "resample_mean_action": True})
    full = td.reshape(-1)
    changed = full.clone()
    changed.set((G, "dirichlet_counts"), full.get((G, "dirichlet_counts")) + 50.0)
    assert loss_at(old, changed) != loss_at(old, full)


def test_missing_stored_mean_action_is_a_clear_error():
    agents, td = rollout(resample=False)
    batch = replay_entry(agents[G], td).exclude(KEY)
    with pytest.raises(KeyError, match="reads the acting mean action"):
        agents[G].loss(batch)


def count_draws(monkeypatch) -> list[int]:
    """Count ``Dirichlet.sample`` calls (one per mean-action computation)."""
    calls = [0]
    sample = torch.distributions.Dirichlet.sample

    def counted(self, *args, **kwargs):
        calls[0] += 1
        return sample(self, *args, **kwargs)

    monkeypatch.setattr(torch.distributions.Dirichlet, "sample", counted)
    return calls


@pytest.mark.parametrize(
    "resample, target, draws",
    [(False, "double", 1), (False, "boltzmann", 1), (False, "max", 1), (True, "double", 3)],
)
def test_dirichlet_draws_per_loss_call(monkeypatch, resample, target, draws):
    agents, td = rollout(resample=resample)
    loss = agents[G].loss
    loss.target = target
    batch = td.reshape(-1).select(*loss.in_keys, strict=False)
    calls = count_draws(monkeypatch)
    loss(batch)
    assert calls[0] == draws
    if resample:  # what the replay keeps without the option: no mean action to reuse
        assert KEY not in batch.keys(True)


@pytest.mark.parametrize("resample", [False, True])
def test_next_state_passes_share_one_draw(resample):
    """At construction the target network equals the online one, so the two passes on s'
    give the same Q values exactly when they see the same mean action."""
    agents, td = rollout(resample=resample)
    loss = agents[G].loss
    seen: list[torch.Tensor] = []
    head = agents[G].value_network.module["q_head"]
    hook = head.register_forward_hook(lambda m, a, out: seen.append(out.get((G, "action_value"))))
    try:
        torch.manual_seed(3)
        loss(td.reshape(-1).select(*loss.in_keys, strict=False))
    finally:
        hook.remove()
    assert len(seen) == 3  # online on s, target on s', online on s'
    assert torch.equal(seen[1], seen[2]) is not resample


def test_replay_keeps_the_acting_mean_action():
    agents, td = rollout(resample=False)
    t = compose_config(POMFQ_TINY).train
    for n_step in (1, 3):
        buffers = make_buffers(agents, t, torch.device("cpu"))
        extend_buffers(buffers, agents, td, ["red", "blue"], n_step, 0.95)
        for g in ("red", "blue"):
            stored = buffers[g][: len(buffers[g])]
            torch.testing.assert_close(
                stored.get((g, "mean_action")), td.reshape(-1)[g, "mean_action"]
            )


@pytest.mark.parametrize("shared", ["true", "false"])
def test_tiny_training_keeps_the_mean_action_in_the_replay(tmp_path, shared):
    cfg = compose_config([*POMFQ_TINY, f"train.shared_network={shared}"])
    run = SelfPlayTraining(cfg, tmp_path / "run")
    last = run.run()
    assert torch.isfinite(torch.tensor(last["red/loss"]))
    for g, buf in run.buffers.items():
        stored = buf[: len(buf)]
        mean = stored.get((g, "mean_action"))
        assert len(buf) > 0 and mean.shape[-1] == 21
        torch.testing.assert_close(mean.sum(-1), torch.ones(mean.shape[:-1]))


def test_tiny_training_resumes_exactly(tmp_path, monkeypatch):
    opts = [
        *POMFQ_TINY,
        "train.shared_network=true",
        "train.steps_per_batch=7",
        "train.checkpoint_every=0",
        "train.episodes=4",
    ]
    train(compose_config(opts), tmp_path / "full")
    signal_at(monkeypatch, 2, signal.SIGTERM)
    with pytest.raises(TrainingInterrupted):
        train(compose_config(opts), tmp_path / "cut")
    monkeypatch.undo()
    train(compose_config([*opts, f"train.resume={tmp_path / 'cut'}"]), tmp_path / "ignored")
    assert rows(tmp_path / "cut") == rows(tmp_path / "full")
    res = faceoff(tmp_path / "cut", "random", rounds=2, num_envs=1, progress=False)
    assert res.rounds == 2


def test_network_given_rejects_a_learned_or_derived_mean_action():
    g, a = "red", 5
    head = QHead(state_dim=6, n_actions=a, group=g, state_key=(g, "observation"))
    learned = TensorDictModule(torch.nn.Linear(6, a), [(g, "observation")], [KEY])
    with pytest.raises(ValueError, match="has parameters"):
        network_given(TensorDictSequential(learned, head), KEY)
    gate = TensorDictModule(lambda m: m.float(), [(g, "neighbor_mask")], [(g, "gate")])
    gated = MeanActionAggregator(group=g, gate_key=(g, "gate"))
    with pytest.raises(ValueError, match="from other modules' outputs"):
        network_given(TensorDictSequential(gate, gated, head), KEY)
    with pytest.raises(ValueError, match="no top-level module"):
        network_given(TensorDictSequential(head), KEY)
    plain = TensorDictSequential(MeanActionAggregator(group=g), head)
    assert list(network_given(plain, KEY).module) == [head]
    # GAMFQ's mean action reads its learned gate: the loss refuses to take it as given
    gamfq = build_agent("gamfq", tiny_env(), g, {"hidden": 16, "gat_hidden": 16})
    with pytest.raises(ValueError, match="cannot be taken as given"):
        MeanFieldDQNLoss(gamfq.value_network, group=g, reuse_mean_action=True)
