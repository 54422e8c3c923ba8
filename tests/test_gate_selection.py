"""Control tests of GAMFQ's hard attention (issue 11): does the gate learn a selection?

The task (``gamfq_trl.evaluation.gate_probe``): half of every agent's neighbours are
*informative* (marked in their observation) and the reward depends only on their previous
actions; the other half act at random. The network is GAMFQ's own (message -> GAT -> hard
attention -> gated mean action -> Q head) trained by ``MeanFieldDQNLoss`` with the gate's
loss terms. After 300 updates the gate must keep the informative neighbours (keep
probability >= 0.9) and drop the noise ones (<= 0.2); in the noise control, where every
neighbour's visible action is noise, the keep-fraction must fall.

Measured on this 2-core CPU, one thread (keep probability on a held-out batch; seeds 0-3):

* ``algo.gate=paper`` (today's straight-through Gumbel on the GAT features) **fails the noise
  control on every seed**: 0.62 -> 1.00, 0.48 -> 0.95, 0.53 -> 0.97, 0.49 -> 0.76. On the
  selection task it keeps 1.00 / 0.00 (informative / noise) on seeds 0-2 but drifts to
  keep-all (1.00 / 1.00) on seed 3: where the informative signal is strong it can select,
  but it cannot drop neighbours that carry nothing (the straight-through gradient of the
  normalised mean favours "keep").
* the default ``score_budget`` (REINFORCE on the TD error + KL budget) keeps 1.00 / 0.00 on
  all four seeds and the noise control falls by 0.34-0.52.

README "GAMFQ's gate" has the table for every candidate.
"""

from __future__ import annotations

import functools

import pytest
import torch

from gamfq_trl.algorithms.gamfq import GATES, GAMFQConfig
from gamfq_trl.evaluation.gate_probe import GateProbeResult, train_gate_probe

DEFAULT = GAMFQConfig().gate
PAPER_FAILS = pytest.mark.xfail(
    strict=True, reason="issue 11: the paper's straight-through gate keeps pure noise"
)


@functools.cache
def probe(gate: str, noise_control: bool) -> GateProbeResult:
    """One training run of the probe, shared by the tests (one thread, seed 0)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return train_gate_probe(gate, noise_control=noise_control, seed=0)
    finally:
        torch.set_num_threads(threads)


def test_default_gate_selects_informative_neighbours() -> None:
    """The default gate keeps the informative neighbours and drops the noise ones."""
    res = probe(DEFAULT, False)
    assert res.informative >= 0.9, res
    assert res.noise <= 0.2, res


@pytest.mark.parametrize("gate", [DEFAULT, pytest.param("paper", marks=PAPER_FAILS)])
def test_gate_noise_control_keep_fraction_falls(gate: str) -> None:
    """With every neighbour's visible action replaced by noise, the keep-fraction falls
    (the paper's gate rises to ~1: 0.62 -> 1.00 at this seed)."""
    res = probe(gate, True)
    assert res.after < res.before - 0.1, res


def test_gate_option_is_validated() -> None:
    """A bad ``algo.gate`` is a one-line error naming the allowed gates."""
    with pytest.raises(ValueError, match="allowed: " + ", ".join(GATES)) as err:
        GAMFQConfig(gate="nope")
    assert "\n" not in str(err.value)


def _gate_loss_and_batch(**cfg_overrides):
    """A small GAMFQ network on the probe's batch, with the loss of ``GAMFQConfig(**...)``."""
    from tensordict.nn import TensorDictSequential

    from gamfq_trl.algorithms.gamfq import gate_loss_options, gate_modules
    from gamfq_trl.evaluation.gate_probe import GROUP, gate_task_batch
    from gamfq_trl.modules import ObservationEncoder, QHead
    from gamfq_trl.objectives import MeanFieldDQNLoss

    torch.manual_seed(0)
    td, _ = gate_task_batch(torch.Generator().manual_seed(0), worlds=4)
    # recurrent=True: the trunk state is "hidden"
    cfg = GAMFQConfig(hidden=16, gat_hidden=16, gat_heads=2, recurrent=True, **cfg_overrides)
    net = TensorDictSequential(
        {
            "encoder": ObservationEncoder(4, 16, group=GROUP, out_keys=[(GROUP, "hidden")]),
            **gate_modules(GROUP, cfg),
            "q_head": QHead(16, 3, 16, group=GROUP),
        }
    )
    return MeanFieldDQNLoss(net, gamma=0.0, group=GROUP, **gate_loss_options(cfg)), td


def _gate_grads(loss) -> list:
    return [p.grad for p in loss.q_network_params["module", "hard_attention"].values(True, True)]


def test_default_gate_loss_terms_train_the_attention() -> None:
    """The default gate's terms come out of the loss as ``loss_*`` entries (the training loop
    sums them), the sample carries no gradient, and the terms reach the gate's MLP."""
    loss, td = _gate_loss_and_batch()
    out = loss(td)
    assert {"loss_gate_prior", "loss_gate_score"} <= set(out.keys())
    out["loss"].backward(
        retain_graph=True
    )  # the TD loss alone: no gradient to the gate through the sample
    assert all(g is None or (g == 0).all() for g in _gate_grads(loss))
    (out["loss_gate_prior"] + out["loss_gate_score"]).backward()
    assert all(g is not None and g.abs().sum() > 0 for g in _gate_grads(loss))


def test_gate_warmup_holds_the_gate_terms_back_until_its_fraction() -> None:
    """``algo.gate_warmup``: before ``set_progress`` reaches it the gate terms are logged but
    give the attention no gradient; from then on they train it."""
    loss, td = _gate_loss_and_batch(gate_warmup=1.0)
    for fraction, trained in ((0.0, False), (0.99, False), (1.0, True)):
        loss.zero_grad(set_to_none=True)
        loss.set_progress(fraction)
        out = loss(td)
        assert float(out["loss_gate_prior"].detach()) > 0  # still computed and logged
        sum(v for k, v in out.items() if k.startswith("loss")).backward()
        grads = _gate_grads(loss)
        if trained:
            assert all(g is not None and g.abs().sum() > 0 for g in grads), fraction
        else:
            assert all(g is None or (g == 0).all() for g in grads), fraction
    with pytest.raises(ValueError, match="algo.gate_warmup=-1"):
        GAMFQConfig(gate_warmup=-1)
