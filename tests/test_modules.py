"""Unit tests of the GAMFQ building blocks: shapes, masks, equivariance, gradients."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential, set_interaction_type

from gamfq_trl.modules import (
    BoltzmannActionSelector,
    DirichletMeanAction,
    GATScheduler,
    HardAttention,
    MeanActionAggregator,
    MessageEncoder,
    MultiAgentLSTM,
    ObservationEncoder,
    QHead,
    RandomGate,
)

G, B, N, K, A, OBS = "red", 3, 6, 4, 5, 7


def make_td(seed: int = 0) -> TensorDict:
    gen = torch.Generator().manual_seed(seed)
    mask = torch.rand(B, N, K, generator=gen) > 0.3
    return TensorDict(
        {
            G: {
                "observation": torch.randn(B, N, OBS, generator=gen),
                "prev_action": torch.eye(A)[torch.randint(A, (B, N), generator=gen)],
                "neighbor_index": torch.randint(N, (B, N, K), generator=gen),
                "neighbor_mask": mask,
                "mask": torch.ones(B, N, dtype=torch.bool),
                "lstm_h": torch.zeros(B, N, 16),
                "lstm_c": torch.zeros(B, N, 16),
            }
        },
        [B],
    )


def make_loss_td() -> TensorDict:
    """A transition batch for the loss: :func:`make_td` with actions, and a ``next`` with
    rewards and no terminal step."""
    td = make_td()
    nxt = make_td(1)
    nxt[G, "reward"] = torch.randn(B, N, 1)
    nxt[G, "terminated"] = torch.zeros(B, N, 1, dtype=torch.bool)
    td[G, "action"] = torch.randint(A, (B, N))
    td["next"] = nxt
    return td


def gamfq_net() -> TensorDictSequential:
    return TensorDictSequential(
        ObservationEncoder(OBS, 16, group=G),
        MultiAgentLSTM(16, 16, group=G),
        MessageEncoder(16, 16, group=G),
        GATScheduler(16, 16, heads=2, group=G),
        HardAttention(16, 16, group=G),
        MeanActionAggregator(group=G, gate_key=(G, "gate")),
        QHead(16, A, 16, group=G),
    )


def test_pipeline_shapes():
    td = gamfq_net()(make_td())
    assert td[G, "action_value"].shape == (B, N, A)
    assert td[G, "gate"].shape == (B, N, K)
    assert td[G, "mean_action"].shape == (B, N, A)
    assert td["next", G, "lstm_h"].shape == (B, N, 16)


def test_lstm_state_is_carried():
    lstm = MultiAgentLSTM(OBS, 16, group=G)
    td = make_td().set((G, "embedding"), make_td()[G, "observation"])
    out1 = lstm(td.clone())["next", G, "lstm_h"]
    td2 = td.clone().set((G, "lstm_h"), out1).set((G, "lstm_c"), torch.ones(B, N, 16))
    out2 = lstm(td2)["next", G, "lstm_h"]
    assert not torch.allclose(out1, out2)


def test_mean_action_hand_made_neighbourhood():
    prev = torch.eye(3)[[0, 1, 2, 2]].unsqueeze(0)  # agents' previous actions 0,1,2,2
    index = torch.tensor([[[1, 2, 3], [0, 0, 0], [0, 1, 3]]])
    mask = torch.tensor([[[True, True, True], [True, False, False], [False, False, False]]])
    gate = torch.tensor([[[1.0, 0.0, 1.0], [0.0, 1.0, 1.0], [1.0, 1.0, 1.0]]])
    td = TensorDict(
        {G: {"prev_action": prev, "neighbor_index": index, "neighbor_mask": mask, "gate": gate}},
        [1],
    )
    uniform = MeanActionAggregator(group=G)(td.clone())[G, "mean_action"][0]
    torch.testing.assert_close(uniform[0], torch.tensor([0.0, 1 / 3, 2 / 3]))
    torch.testing.assert_close(uniform[1], torch.tensor([1.0, 0.0, 0.0]))
    torch.testing.assert_close(uniform[2], torch.zeros(3))  # no neighbour -> zeros
    gated = MeanActionAggregator(group=G, gate_key=(G, "gate"))(td.clone())[G, "mean_action"][0]
    torch.testing.assert_close(gated[0], torch.tensor([0.0, 0.5, 0.5]))  # agents 1 and 3
    torch.testing.assert_close(gated[1], torch.zeros(3))  # gate drops the only neighbour
    torch.testing.assert_close(gated[2], torch.zeros(3))  # masked slots never count


def test_masked_neighbours_never_selected_nor_contribute():
    td = gamfq_net()(make_td())
    mask = td[G, "neighbor_mask"]
    assert (td[G, "gate"][~mask] == 0).all()
    # changing the previous action of agents only reachable through masked slots changes nothing
    td2 = make_td()
    td2[G, "neighbor_mask"][:] = False
    td2[G, "neighbor_mask"][..., 0] = True
    agg = MeanActionAggregator(group=G)
    out = agg(td2.clone())[G, "mean_action"]
    idx0 = td2[G, "neighbor_index"][..., 0]
    expected = torch.stack([td2[G, "prev_action"][b][idx0[b]] for b in range(B)])
    torch.testing.assert_close(out, expected)


def test_permutation_equivariance_over_neighbours():
    net = gamfq_net()
    td = make_td()
    perm = torch.randperm(K)
    td_perm = td.clone()
    td_perm[G, "neighbor_index"] = td[G, "neighbor_index"][..., perm]
    td_perm[G, "neighbor_mask"] = td[G, "neighbor_mask"][..., perm]
    with set_interaction_type("deterministic"), torch.no_grad():
        out = net(td.clone())
        out_perm = net(td_perm)
    torch.testing.assert_close(out[G, "node_feature"], out_perm[G, "node_feature"])
    torch.testing.assert_close(out[G, "gate"][..., perm], out_perm[G, "gate"])
    torch.testing.assert_close(out[G, "action_value"], out_perm[G, "action_value"])


def test_gradient_reaches_gat_and_attention():
    net = gamfq_net()
    td = net(make_td())
    td[G, "action_value"].pow(2).sum().backward()
    gat, att = net.module[3], net.module[4]
    for name, mod in (("gat", gat), ("attention", att), ("message", net.module[2])):
        grads = [p.grad for p in mod.parameters()]
        assert all(g is not None for g in grads), name
        assert sum(g.abs().sum() for g in grads) > 0, name


def test_gat_ignores_masked_neighbours():
    gat = GATScheduler(8, 8, heads=2, group=G)
    td = TensorDict(
        {
            G: {
                "message": torch.randn(1, 3, 8),
                "neighbor_index": torch.tensor([[[1, 2], [0, 2], [0, 1]]]),
                "neighbor_mask": torch.tensor([[[True, False], [True, True], [False, False]]]),
            }
        },
        [1],
    )
    out = gat(td.clone())
    td2 = td.clone()
    td2[G, "message"][0, 2] = torch.randn(8)  # agent 2 is masked for agents 0 and 2
    out2 = gat(td2)
    torch.testing.assert_close(out[G, "node_feature"][0, 0], out2[G, "node_feature"][0, 0])
    assert out[G, "gat_weight"][0, 0, 2] == 0


def test_random_gate_keeps_half():
    torch.manual_seed(0)
    td = TensorDict({G: {"neighbor_mask": torch.ones(1, 100, 20, dtype=torch.bool)}}, [1])
    gate = RandomGate(0.5, group=G)(td)[G, "gate"]
    assert 0.45 < gate.mean().item() < 0.55
    with pytest.raises(ValueError, match="p=1.5"):
        RandomGate(1.5)


def test_dirichlet_counts_accumulate_and_sample_mean():
    torch.manual_seed(0)
    d = DirichletMeanAction(3, group=G, n_samples=200)
    prev = torch.eye(3)[[1, 1, 1]].unsqueeze(0)
    td = TensorDict(
        {
            G: {
                "prev_action": prev,
                "neighbor_index": torch.tensor([[[1, 2], [0, 2], [0, 1]]]),
                "neighbor_mask": torch.ones(1, 3, 2, dtype=torch.bool),
                "dirichlet_counts": torch.zeros(1, 3, 3),
            }
        },
        [1],
    )
    counts = torch.zeros(1, 3, 3)
    for _ in range(10):
        td[G, "dirichlet_counts"] = counts
        out = d(td.clone())
        counts = out["next", G, "dirichlet_counts"]
    torch.testing.assert_close(counts[0, 0], torch.tensor([0.0, 20.0, 0.0]))
    mean = out[G, "mean_action"][0, 0]
    # Dir(1 + c): expected mean (1, 21, 1) / 23
    torch.testing.assert_close(mean, torch.tensor([1.0, 21.0, 1.0]) / 23, atol=0.03, rtol=0)


def test_boltzmann_selector_explores_then_greedy():
    sel = BoltzmannActionSelector(group=G, temperature_start=100.0, temperature_end=0.0)
    q = torch.zeros(1, 500, A)
    q[..., 2] = 1.0
    td = TensorDict({G: {"action_value": q, "mask": torch.ones(1, 500, dtype=torch.bool)}}, [1])
    early = sel(td.clone())
    assert early[G, "action"].unique().numel() == A
    assert early[G, "action_entropy"].mean() > 0.95 * torch.log(torch.tensor(float(A)))
    sel.set_progress(1.0)
    late = sel(td.clone())
    assert (late[G, "action"] == 2).all()
    with set_interaction_type("deterministic"):
        sel.set_progress(0.0)
        assert (sel(td.clone())[G, "action"] == 2).all()


def test_selector_dead_agents_get_noop():
    sel = BoltzmannActionSelector(group=G)
    mask = torch.tensor([[True, False, True]])
    td = TensorDict({G: {"action_value": torch.randn(1, 3, A), "mask": mask}}, [1])
    assert sel(td)[G, "action"][0, 1] == 0


def test_hard_attention_fast_pair_logits_match_naive():
    att = HardAttention(8, 16, group=G)
    net = att.module
    with torch.no_grad():
        net.norm.weight.uniform_(0.5, 1.5)
        net.norm.bias.uniform_(-0.5, 0.5)
    feature = torch.randn(3, 6, 8) * 2 + 1
    index = torch.randint(6, (3, 6, 4))
    neigh = torch.stack([feature[b][index[b]] for b in range(3)])
    own = feature.unsqueeze(-2).expand_as(neigh)
    naive = net.mlp(net.norm(torch.cat([own, neigh], dim=-1)))
    torch.testing.assert_close(net.pair_logits(feature, index), naive, atol=1e-5, rtol=1e-4)


def test_hard_attention_masked_slots_and_binary_gumbel():
    """Only real slots are computed (same logits as the dense path, zero elsewhere); the
    sampled gate is a two-class straight-through Gumbel-softmax: P(keep) = sigmoid(logit
    difference), and the gradient is the soft sample's."""
    att = HardAttention(8, 16, tau=0.5, group=G)
    net = att.module
    feature = torch.randn(2, 6, 8, requires_grad=True)
    index = torch.randint(6, (2, 6, 4))
    mask = torch.rand(2, 6, 4) < 0.5
    dense = net.pair_logits(feature, index)
    with set_interaction_type("deterministic"):
        gate, diff = net(feature, index, mask)
    want = dense[..., 1] - dense[..., 0]
    torch.testing.assert_close(diff[mask], want[mask], atol=1e-5, rtol=1e-4)
    assert (diff[~mask] == 0).all() and (gate[~mask] == 0).all()
    assert torch.equal(gate[mask], (want[mask] > 0).float())
    # sampling frequency of keep against sigmoid(diff), 4000 draws per slot
    torch.manual_seed(0)
    with set_interaction_type("random"), torch.no_grad():
        draws = torch.stack([net(feature, index, mask)[0] for _ in range(4000)])
    freq = draws.mean(0)[mask]
    assert (freq - torch.sigmoid(want[mask].detach())).abs().max() < 0.03
    assert set(draws.unique().tolist()) <= {0.0, 1.0}
    # straight-through gradient: d gate / d diff = sigmoid'((diff + noise) / tau) / tau > 0
    with set_interaction_type("random"):
        gate, diff = net(feature, index, mask)
    (gate.sum()).backward()
    assert feature.grad is not None and feature.grad.abs().sum() > 0


def test_loss_backward_trains_gat_and_attention():
    """Regression: LossModule runs forward in deterministic exploration mode, which took the
    hard attention's argmax branch and left the GAT without gradient."""
    from gamfq_trl.objectives import MeanFieldDQNLoss

    net = gamfq_net()
    loss = MeanFieldDQNLoss(net, group=G)
    td = make_loss_td()
    loss(td)["loss"].backward()
    params = loss.q_network_params
    for idx in ("2", "3", "4"):  # message encoder, GAT, hard attention
        grads = [p.grad for p in params["module", idx].values(True, True)]
        assert all(g is not None for g in grads), idx
        assert sum(g.abs().sum() for g in grads) > 0, idx


def test_gat_matches_equations_13_14():
    """The scheduler against a direct transcription of Eq. 13-14, one agent at a time."""
    import torch.nn.functional as F

    gat = GATScheduler(8, 8, heads=2, group=G)
    net = gat.module
    msg = torch.randn(1, 4, 8)
    index = torch.tensor([[[1, 2, 3], [0, 2, 0], [0, 1, 3], [2, 2, 2]]])
    mask = torch.tensor(
        [[[True, True, False], [True, True, False], [True, False, True], [True, False, False]]]
    )
    td = TensorDict({G: {"message": msg, "neighbor_index": index, "neighbor_mask": mask}}, [1])
    out = gat(td)[G, "node_feature"][0]
    wm = net.proj(msg[0]).reshape(4, 2, 4)  # W_S m, per head
    for j in range(4):
        slots = [j] + [int(index[0, j, k]) for k in range(3) if mask[0, j, k]]
        for h in range(2):
            e = torch.stack(
                [
                    F.leaky_relu(net.att_self[h] @ wm[j, h] + net.att_other[h] @ wm[i, h], 0.2)
                    for i in slots
                ]
            )
            alpha = torch.softmax(e, 0)
            expected = F.elu(sum(a * wm[i, h] for a, i in zip(alpha, slots)))
            torch.testing.assert_close(out[j, h * 4 : (h + 1) * 4], expected)


def test_gat_and_attention_batched_equal_per_world():
    """Batched worlds give the same outputs as each world alone (neighbour indices are
    per world: a wrong flat offset would mix worlds)."""
    gat = GATScheduler(8, 8, heads=2, group=G)
    att = HardAttention(8, 8, group=G)
    msg = torch.randn(3, 5, 8)
    index = torch.randint(5, (3, 5, 4))
    mask = torch.rand(3, 5, 4) < 0.6
    td = TensorDict({G: {"message": msg, "neighbor_index": index, "neighbor_mask": mask}}, [3])
    with set_interaction_type("deterministic"):
        both = att(gat(td.clone()))
        for b in range(3):
            one = att(gat(td[b : b + 1].clone()))
            for key in ("node_feature", "gat_weight", "gate", "gate_logit"):
                torch.testing.assert_close(one[G, key][0], both[G, key][b], msg=key)


def test_message_encoder_detach_blocks_the_gradient_and_keeps_parameter_names():
    from gamfq_trl.modules import MessageEncoder

    plain, detached = (
        MessageEncoder(8, 4, group="g"),
        MessageEncoder(8, 4, group="g", detach_input=True),
    )
    assert list(plain.state_dict()) == list(detached.state_dict())  # checkpoints stay loadable
    for enc, grad in ((plain, True), (detached, False)):
        h = torch.randn(3, 5, 8, requires_grad=True)
        out = enc(TensorDict({"g": {"hidden": h}}, [3]))["g", "message"]
        out.sum().backward()
        assert (h.grad is not None and h.grad.abs().sum() > 0) == grad


def test_neighbor_pairs_memo_follows_identity_and_version():
    """One network pass checks, offsets and ``nonzero``s the neighbour index once; a new or
    modified index (or mask) is recomputed, and a bad index still raises."""
    from gamfq_trl.modules._utils import flat_neighbor_index, neighbor_pairs

    td = make_td()
    index, mask = td[G, "neighbor_index"], td[G, "neighbor_mask"]
    first = neighbor_pairs(index, mask, N)
    assert neighbor_pairs(index, mask, N) is first
    assert flat_neighbor_index(index, N) is first.flat_index
    assert torch.equal(first.pairs, mask.reshape(-1).nonzero().squeeze(-1))
    assert torch.equal(first.source, first.flat_index[first.pairs])
    assert torch.equal(first.rows, first.pairs // K)
    mask[0, 0] = ~mask[0, 0]  # in place: the version changes
    again = neighbor_pairs(index, mask, N)
    assert again is not first
    assert torch.equal(again.pairs, mask.reshape(-1).nonzero().squeeze(-1))
    assert neighbor_pairs(index.clone(), mask, N) is not again  # another tensor object
    index[0, 0, 0] = N  # out of range, in place
    for _ in range(2):
        with pytest.raises(ValueError, match="outside"):
            neighbor_pairs(index, mask, N)


def test_score_function_gate_carries_no_gradient():
    """The score-function gate is written without gradient (the logits keep theirs), so the
    backward pass does not run through the mean action."""
    td = make_td()
    td.set((G, "node_feature"), torch.randn(B, N, 8, requires_grad=True))
    att = HardAttention(8, 16, estimator="score_function", group=G)
    out = att(td)
    assert not out[G, "gate"].requires_grad
    assert out[G, "gate_logit"].requires_grad and out[G, "gate_log_prob"].requires_grad
    straight = HardAttention(8, 16, estimator="straight_through", group=G)(td.clone())
    assert straight[G, "gate"].requires_grad


def test_mean_action_real_slots_equal_dense_formula():
    """The aggregator sums over the real slots only: exactly the dense
    ``masked_mean_action`` (one-hot actions, 0/1 gates), gate gradients included, also with
    a pool of several groups."""
    from gamfq_trl.modules import masked_mean_action

    gen = torch.Generator().manual_seed(3)
    for pool_keys in (["red"], ["red", "blue"]):
        pools = {g: torch.eye(A)[torch.randint(A, (B, N), generator=gen)] for g in pool_keys}
        n_pool = N * len(pool_keys)
        index = torch.randint(n_pool, (B, N, K), generator=gen)
        mask = torch.rand(B, N, K, generator=gen) < 0.5
        gate = (torch.rand(B, N, K, generator=gen) < 0.5).float().requires_grad_()
        keys = [(g, "prev_action") for g in pool_keys]
        agg = MeanActionAggregator(group=G, prev_action_keys=keys, gate_key=(G, "gate"))
        td = TensorDict({g: {"prev_action": p} for g, p in pools.items()}, [B])
        td.update({G: {"neighbor_index": index, "neighbor_mask": mask, "gate": gate}})
        out = agg(td)[G, "mean_action"]
        pool = torch.cat(list(pools.values()), dim=-2)
        dense = masked_mean_action(pool, index, mask.float() * gate)
        assert torch.equal(out, dense)
        w = torch.randn(A)
        (grad,) = torch.autograd.grad((out * w).sum(), gate)
        (grad_dense,) = torch.autograd.grad((dense * w).sum(), gate)
        assert torch.equal(grad[mask], grad_dense[mask])


def _dense_gat_forward(
    self, message: torch.Tensor, index: torch.Tensor, mask: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The GAT layer as it was before the real-pairs version: scores and softmax over the
    dense ``[*B, n, K+1, h]`` slots (slot 0 the agent itself), masked slots at ``-inf``."""
    import torch.nn.functional as F

    from gamfq_trl.modules._utils import gather_neighbors

    wm = self.proj(message)
    lead, hidden = wm.shape[:-1], wm.shape[-1]
    wm_heads = wm.reshape(*lead, self.heads, self.head_dim)
    s_self = (wm_heads * self.att_self).sum(-1)
    s_other = (wm_heads * self.att_other).sum(-1)
    other = torch.cat([s_other.unsqueeze(-2), gather_neighbors(s_other, index)], dim=-2)
    scores = F.leaky_relu(s_self.unsqueeze(-2) + other, self.negative_slope)
    valid = torch.cat([torch.ones_like(mask[..., :1]), mask], dim=-1)
    alpha = torch.softmax(scores.masked_fill(~valid.unsqueeze(-1), float("-inf")), dim=-2)
    neigh = gather_neighbors(wm_heads.reshape(*lead, hidden), index)
    neigh = neigh.reshape(*index.shape, self.heads, self.head_dim)  # [*B, n, K, h, d]
    weighted = alpha[..., :1, :].transpose(-1, -2) * wm_heads
    weighted = weighted + (alpha[..., 1:, :].unsqueeze(-1) * neigh).sum(-3)
    return F.elu(weighted).reshape(*lead, -1), alpha.mean(-1)


@pytest.mark.parametrize(
    ("dtype", "scale"), [(torch.float32, 1.0), (torch.float64, 1.0), (torch.float64, 30.0)]
)
def test_gat_real_pairs_equal_dense_softmax(dtype, scale):
    """The GAT's softmax and weighted sum over the real pairs only equal the dense
    formulation (outputs, head-averaged weights, and gradients of the messages and every
    parameter): to rounding in float32 (the sums run in another order), to 1e-12 in float64,
    also with scores of ~100 (exp overflows without the per-agent max shift; in float32 the
    saturated softmax leaves ``att_self``'s gradient to rounding in both versions). An agent
    without neighbours is included."""
    import types

    gen = torch.Generator().manual_seed(5)
    torch.manual_seed(5)
    gat = GATScheduler(8, 8, heads=2, group=G).to(dtype)
    with torch.no_grad():
        gat.module.att_self.mul_(scale)
    dense = GATScheduler(8, 8, heads=2, group=G).to(dtype)
    dense.load_state_dict(gat.state_dict())
    dense.module.forward = types.MethodType(_dense_gat_forward, dense.module)
    msg = torch.randn(B, N, 8, generator=gen, dtype=dtype)
    index = torch.randint(N, (B, N, K), generator=gen)
    mask = torch.rand(B, N, K, generator=gen) < 0.5
    mask[0, 0] = False  # an agent without neighbours
    tol = {"rtol": 1e-5, "atol": 1e-6} if dtype == torch.float32 else {"rtol": 1e-12, "atol": 0}
    results = []
    for mod in (gat, dense):
        m = msg.clone().requires_grad_()
        td = TensorDict({G: {"message": m, "neighbor_index": index, "neighbor_mask": mask}}, [B])
        out = mod(td)
        feat, weight = out[G, "node_feature"], out[G, "gat_weight"]
        w = torch.linspace(-1, 1, feat.numel(), dtype=dtype).reshape(feat.shape)
        grads = torch.autograd.grad((feat * w).sum(), [m, *mod.parameters()])
        results.append((feat, weight, grads))
    (feat, weight, grads), (feat_d, weight_d, grads_d) = results
    assert torch.isfinite(feat).all()
    torch.testing.assert_close(feat, feat_d, **tol)
    torch.testing.assert_close(weight, weight_d, **tol)
    assert torch.equal(weight[..., 1:] == 0, ~mask) and bool((weight[0, 0, 0] == 1).all())
    # each gradient to rounding of its largest entry; one that vanishes in exact arithmetic
    # (att_self's, where the softmax saturates) to rounding of the largest overall
    top = max(g.abs().max() for g in grads_d)
    for g, g_d in zip(grads, grads_d, strict=True):
        assert (g - g_d).abs().max() <= tol["rtol"] * torch.maximum(g_d.abs().max(), 1e-4 * top)


def _reference_pair_logit_diff(self, feature: torch.Tensor, pairs) -> torch.Tensor:
    """The hard attention's logit difference as it was computed before
    ``pair_logit_diff``: both output units of :meth:`pair_logits` on the real pairs."""
    logits = self.pair_logits(feature, None, pairs)
    return logits[:, 1] - logits[:, 0]


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("estimator", ["straight_through", "score_function"])
def test_loss_matches_reference_gat_and_attention(estimator, dtype):
    """The mean-field DQN loss of a GAMFQ network (gate terms on) against the same network
    with the reference GAT (dense softmax) and hard attention (both logits, then their
    difference), same batch and same random draws. Float32: the loss terms agree to 1e-6
    relative, every parameter gradient to 1e-5 of its largest entry (the score-function
    and softmax gradients are sums with cancellation, summed in another order), or 1e-8 of
    the largest gradient for one that is zero in exact arithmetic (att_self's, when no
    score is clipped by the LeakyReLU). Float64: the same to 1e-12 and 1e-11."""
    import types

    from gamfq_trl.objectives import MeanFieldDQNLoss

    td = make_loss_td()
    td = td.apply(lambda x: x.to(dtype) if x.is_floating_point() else x)
    results = []
    for reference in (False, True):
        torch.manual_seed(0)
        net = gamfq_net()
        net.module[4] = HardAttention(16, 16, group=G, estimator=estimator)
        net = net.to(dtype)
        if reference:
            gat, att = net.module[3].module, net.module[4].module
            gat.forward = types.MethodType(_dense_gat_forward, gat)
            att.pair_logit_diff = types.MethodType(_reference_pair_logit_diff, att)
        loss = MeanFieldDQNLoss(
            net,
            group=G,
            gate_prior_coef=0.1,
            gate_score_coef=1.0 if estimator == "score_function" else 0.0,
        )
        torch.manual_seed(1)
        terms = loss(td.clone())
        total = sum(v for k, v in terms.items() if k.startswith("loss"))
        total.backward()
        grads = {k: v.grad for k, v in loss.q_network_params.items(True, True)}
        results.append((terms, grads))
    (terms, grads), (terms_r, grads_r) = results
    rtol, gtol = (1e-6, 1e-5) if dtype == torch.float32 else (1e-12, 1e-11)
    for key in sorted(terms_r.keys()):  # a TensorDict iterates over its batch dim
        torch.testing.assert_close(terms[key], terms_r[key], rtol=rtol, atol=rtol, msg=key)
    assert grads.keys() == grads_r.keys()
    top = max(g.abs().max() for g in grads_r.values())
    for key, g_r in grads_r.items():
        err = (grads[key] - g_r).abs().max()
        assert err <= gtol * torch.maximum(g_r.abs().max(), 1e-3 * top), (key, err)


@pytest.mark.parametrize("estimator", ["straight_through", "score_function"])
def test_gat_and_attention_without_any_neighbour(estimator):
    """No real pair in the whole batch (every neighbour slot masked): the GAT keeps only the
    agent's own slot, the gate and its logits are all zero, and the backward pass runs."""
    gat = GATScheduler(8, 8, heads=2, group=G)
    att = HardAttention(8, 8, group=G, estimator=estimator)
    msg = torch.randn(2, 5, 8, requires_grad=True)
    mask = torch.zeros(2, 5, 3, dtype=torch.bool)
    td = TensorDict(
        {G: {"message": msg, "neighbor_index": torch.zeros(2, 5, 3, dtype=torch.long)}}, [2]
    )
    td[G, "neighbor_mask"] = mask
    out = att(gat(td))
    assert (out[G, "gat_weight"][..., 0] == 1).all() and (out[G, "gat_weight"][..., 1:] == 0).all()
    wm = gat.module.proj(msg)
    torch.testing.assert_close(out[G, "node_feature"], torch.nn.functional.elu(wm))
    for key in ("gate", "gate_logit"):
        assert out[G, key].shape == (2, 5, 3) and (out[G, key] == 0).all()
    (out[G, "node_feature"].sum() + out[G, "gate_logit"].sum()).backward()
    assert msg.grad is not None


def test_dueling_q_head_is_a_value_plus_centred_advantages():
    from gamfq_trl.modules import QHead

    torch.manual_seed(0)
    td = TensorDict(
        {"red": {"hidden": torch.randn(3, 4, 8), "mean_action": torch.rand(3, 4, 5)}}, [3]
    )
    plain, dueling = QHead(8, 5, 16, group="red"), QHead(8, 5, 16, group="red", dueling=True)
    last = dueling.module.net[-1]
    assert last.out_features == 6 and plain.module.net[-1].out_features == 5
    q = dueling(td.clone())["red", "action_value"]
    assert q.shape == (3, 4, 5)
    raw = dueling.module.net(td["red", "hidden"], td["red", "mean_action"])
    # the mean over actions is the value output; the differences are the advantages'
    torch.testing.assert_close(q.mean(-1), raw[..., -1])
    torch.testing.assert_close(q - q[..., :1], raw[..., :-1] - raw[..., :1])
    with torch.no_grad():  # moving the value output moves every action's Q alike
        last.bias[-1] += 1.0
    torch.testing.assert_close(dueling(td.clone())["red", "action_value"], q + 1.0)
