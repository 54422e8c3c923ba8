"""Mean-field DQN loss (paper Eq. 16-17) for one agent group."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase, TensorDictSequential, dispatch
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.objectives.utils import ValueEstimators, distance_loss
from torchrl.objectives.value import TD0Estimator
from torchrl.objectives.value.functional import td0_return_estimate

from gamfq_trl.modules.exploration import BoltzmannActionSelector, boltzmann_probs
from gamfq_trl.objectives.common import GroupLoss

TARGETS = ("boltzmann", "double", "max")


def network_given(network: TensorDictModuleBase, key: NestedKey) -> TensorDictSequential:
    """``network`` without the modules that write ``key``, to run on a tensordict that already
    holds ``key`` (the mean action stored when acting, or one drawn by an earlier pass).

    The result is made of ``network``'s own sub-modules, so it runs with the parameters loaded
    into ``network`` (see :meth:`~gamfq_trl.objectives.common.GroupLoss._run_network`).
    Raises a one-line ``ValueError`` unless taking ``key`` as given cannot change what the
    rest of the network computes or learns: ``network`` is a ``TensorDictSequential``, its
    top-level modules that write ``key`` have no parameters and read only entries of the
    transition (no module of ``network`` writes what they read), and the other modules read
    none of their other outputs. POMFQ's :class:`~gamfq_trl.modules.DirichletMeanAction` and
    MFQ's aggregator pass; GAMFQ's mean action does not (it reads the learned gate, which the
    TD loss trains through the mean action).

    Example:
        >>> from gamfq_trl.modules import MeanActionAggregator, QHead
        >>> net = TensorDictSequential(MeanActionAggregator(group="red"),
        ...     QHead(state_dim=6, n_actions=5, group="red", state_key=("red", "observation")))
        >>> network_given(net, ("red", "mean_action")).in_keys
        [('red', 'observation'), ('red', 'mean_action')]
    """
    key = unravel_key(key)
    if not isinstance(network, TensorDictSequential):
        raise ValueError(
            f"the mean action {key} can be taken as given only in a TensorDictSequential "
            f"network, got {type(network).__name__}"
        )
    children = network.module
    mods = list(children.values()) if isinstance(children, nn.ModuleDict) else list(children)
    outs = [{unravel_key(k) for k in m.out_keys} for m in mods]
    skip = [i for i, o in enumerate(outs) if key in o]
    if not skip:
        raise ValueError(f"no top-level module of the network writes the mean action {key}")
    written = set().union(*outs)
    skipped_outs = set().union(*(outs[i] for i in skip)) - {key}
    for i, m in enumerate(mods):
        reads = {unravel_key(k) for k in m.in_keys}
        name = type(m).__name__
        if i in skip:
            if any(True for _ in m.parameters()):
                raise ValueError(
                    f"{name} writes the mean action {key} and has parameters: the TD loss "
                    "must train them through it, so it cannot be taken as given"
                )
            if reads & written:
                raise ValueError(
                    f"{name} writes the mean action {key} from other modules' outputs "
                    f"{sorted(reads & written, key=str)}, so it cannot be taken as given"
                )
        elif reads & skipped_outs:
            raise ValueError(
                f"{name} reads {sorted(reads & skipped_outs, key=str)}, written beside the "
                f"mean action {key}, so the mean action cannot be taken as given"
            )
    return TensorDictSequential(*[m for i, m in enumerate(mods) if i not in skip])


def value_given(
    network: TensorDictModuleBase, key: NestedKey, value_key: NestedKey
) -> TensorDictSequential | None:
    """The modules of ``network`` that compute ``value_key`` once ``key`` (the mean action) is
    given, for a pass that learns nothing: the module that writes ``key`` is dropped, and with
    it every module whose outputs only it (or other dropped modules) read, learned or not
    (GAMFQ's message, GAT and hard attention). ``None`` when no top-level module writes
    ``key`` or ``network`` is not a ``TensorDictSequential``.

    The loss's online pass on ``s'`` only ranks the next actions for the Boltzmann / double
    target; with the target pass's draw of the next mean action given, it skips GAMFQ's
    attention (a third of that pass) and is the same value for MFQ, whose mean action has no
    parameters. Unlike :func:`network_given`, the result must not be trained through.

    Example:
        >>> from gamfq_trl.modules import MeanActionAggregator, QHead
        >>> net = TensorDictSequential(MeanActionAggregator(group="red"),
        ...     QHead(state_dim=6, n_actions=5, group="red", state_key=("red", "observation")))
        >>> value_given(net, ("red", "mean_action"), ("red", "action_value")).in_keys
        [('red', 'observation'), ('red', 'mean_action')]
    """
    key, value_key = unravel_key(key), unravel_key(value_key)
    if not isinstance(network, TensorDictSequential):
        return None
    children = network.module
    mods = list(children.values()) if isinstance(children, nn.ModuleDict) else list(children)
    outs = [{unravel_key(k) for k in m.out_keys} for m in mods]
    if not any(key in o for o in outs):
        return None
    needed, keep = {value_key}, []
    for m, o in zip(reversed(mods), reversed(outs), strict=True):
        if key in o or not (o & needed):
            continue
        keep.append(m)
        needed |= {unravel_key(k) for k in m.in_keys}
    return TensorDictSequential(*reversed(keep))


class DiscountedTD0Estimator(TD0Estimator):
    """torchrl's ``TD0Estimator`` that also takes a per-sample discount.

    ``y = r + d (1 - terminated) v'`` with ``d`` read from ``("next", discount_key)`` when the
    tensordict holds it (``gamma^k`` for the k-step transitions of
    :func:`~gamfq_trl.training.nstep.n_step_transitions`), else ``gamma``. ``gamma`` is not
    saved in the loss's state dict (it comes from the loss's arguments).

    Example:
        >>> from tensordict import TensorDict
        >>> est = DiscountedTD0Estimator(gamma=0.5, value_network=None, discount_key="d")
        >>> td = TensorDict({"next": {"reward": torch.ones(2, 1),
        ...     "terminated": torch.zeros(2, 1, dtype=torch.bool),
        ...     "done": torch.zeros(2, 1, dtype=torch.bool), "d": torch.tensor([[0.5], [0.25]])}})
        >>> est.value_estimate(td, next_value=torch.full((2, 1), 4.0)).squeeze(-1)
        tensor([3., 2.])
    """

    def __init__(self, *, discount_key: NestedKey | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        self.discount_key = discount_key
        self.register_buffer("gamma", self.gamma, persistent=False)

    def value_estimate(
        self,
        tensordict: TensorDictBase,
        target_params: TensorDictBase | None = None,
        next_value: torch.Tensor | None = None,
        **kwargs,
    ) -> torch.Tensor:
        """The TD(0) target; with a per-sample discount present, that discount is gamma."""
        discount = None
        if self.discount_key is not None:
            discount = tensordict.get(("next", self.discount_key), None)
        if discount is None:
            return super().value_estimate(tensordict, target_params, next_value, **kwargs)
        if next_value is None:
            next_value = self._next_value(tensordict, target_params, kwargs=kwargs)
        return td0_return_estimate(
            gamma=discount,
            next_state_value=next_value,
            reward=tensordict.get(("next", self.tensor_keys.reward)),
            terminated=tensordict.get(("next", self.tensor_keys.terminated)),
        )


class MeanFieldDQNLoss(GroupLoss):
    """TD loss of a mean-field Q network ``Q(s_j, a_j, a~_j)`` over all agents of one group.

    The whole ``q_network`` (encoder -> LSTM step from the stored state -> message -> GAT ->
    hard attention -> mean action -> Q head, or any subset) is re-run inside the loss on the
    sampled transitions, so the TD error reaches every parameter that shapes the mean action:
    the GAT and the Gumbel hard attention are trained by it (the authors' code never trained
    them). The target network is a delayed copy made with ``convert_to_functional``; update it
    with ``torchrl.objectives.SoftUpdate(loss, tau=0.005)``.

    Target (Eq. 17): ``y = r + gamma (1 - terminated) v(s')``, torchrl's TD(0) estimate
    (``default_value_estimator = ValueEstimators.TD0``, built by :meth:`make_value_estimator`
    as a :class:`DiscountedTD0Estimator`), fed a precomputed next value as ``DQNLoss``'s
    double-DQN branch does:

    * ``target="boltzmann"`` (default, Eq. 17): ``v = sum_a pi(a | s', a~') Q_target(s', a, a~')``
      where ``pi`` is the Boltzmann policy of the online network at :attr:`temperature`
      (the acting temperature: pass ``selector=`` to follow a
      :class:`~gamfq_trl.modules.BoltzmannActionSelector`). ``temperature -> 0`` gives double
      DQN.
    * ``target="double"``: ``Q_target(s', argmax_a Q(s', a, a~'), a~')`` (the reference code).
    * ``target="max"``: ``max_a Q_target(s', a, a~')``.

    The next value is computed here because the Boltzmann expectation of Eq. 17 is not one of
    torchrl's estimators, and the mean action ``a~'`` needs the whole network re-run.

    Agents are masked with the alive mask of the step they acted in (``(group, "mask")``);
    the death transition is kept as a real terminal transition.

    ``reuse_mean_action=True`` (POMFQ's default, ``algo.resample_mean_action=false``): the
    mean action is not drawn again where the algorithm does not ask for a new one. The online
    pass on ``s`` reads the mean action the agents acted with (``(group, "mean_action")``,
    written by the policy and kept in the replay entry: :attr:`in_keys` lists it), as the
    original MFQ / POMFQ code stores it with the transition; the two passes on ``s'`` (target,
    and online for the Boltzmann / double target) share the one mean action drawn by the
    first, as the single ``a~'`` of Eq. 17. Only the modules that write the mean action are
    skipped (:func:`network_given`: they must have no parameters and read only the
    transition's entries, so the result is the same algorithm); with a stochastic mean action
    (POMFQ's ``U`` Dirichlet samples) this saves two of the three draws per mini-batch.
    ``False`` (the default of the loss, and GAMFQ's necessity: its gate is trained through
    the mean action) re-runs the whole network on ``s``.

    ``share_next_mean_action=True``: whatever ``reuse_mean_action``, the online pass on
    ``s'``, which only ranks the next actions for the Boltzmann / double target, takes the
    target pass's draw of ``a~'`` and skips the modules that only serve the mean action
    (:func:`value_given`; GAMFQ's message, GAT and hard attention: about 8% of its update).
    For a mean action without parameters or noise (MFQ) this is the same value, and MFQ's
    builder turns it on; for GAMFQ the policy and the value of Eq. 17 then see one draw of
    the gate instead of two independent ones, which learned slower on battle (2 seeds;
    docs/learning.md). ``False`` (default, unless ``reuse_mean_action``) re-runs the whole
    online network on ``s'`` with its own draw.

    Gate terms (GAMFQ's hard attention, ``algo.gate``; README "GAMFQ's gate"), each returned
    as its own ``loss_*`` entry, which the training loop adds to ``loss``:

    * ``gate_prior_coef > 0``: ``loss_gate_prior = c mean KL(Bernoulli(pi) || Bernoulli(p))``
      over the real neighbour slots of the alive agents, ``pi = sigmoid(gate_logit)``,
      ``p = gate_prior``: a budget that makes keeping a neighbour cost something, so only
      neighbours that lower the TD error stay.
    * ``gate_score_coef > 0``: ``loss_gate_score = c mean_j A_j sum_k log p(g_jk)``, the
      REINFORCE (score-function) gradient of the expected TD error over the gate's samples,
      with ``A_j`` the agent's own TD loss minus the batch mean, divided by the batch std
      (detached), and ``log p(g_jk)`` the ``gate_log_prob`` written by
      ``HardAttention(estimator="score_function")``.
    * ``gate_warmup > 0``: both gate terms are returned detached (logged, no gradient) until
      :meth:`set_progress` reports ``fraction >= gate_warmup`` (the training loop passes the
      exploration schedule's fraction, so ``1.0`` = until exploration has decayed). With the
      score-function estimator the gate then keeps its initial keep probabilities while the
      teammates' actions are still mostly random.

    ``advantage_learning = alpha > 0`` (Bellemare et al. 2016, "Increasing the action gap"):
    the target becomes ``y - alpha (max_b Q(s, b) - Q(s, a))``, with ``Q(s, .)`` the online
    pass on ``s`` (detached; the paper reads the target network, which would cost a third
    network pass here). Its fixed point keeps the greedy action and value of ``Q*`` and
    multiplies every other action's gap to it by ``1 / (1 - alpha)``, so the ranking of the
    actions is robust to small errors of the regression; 0 (default): the plain TD target.

    Args:
        q_network: a TensorDictModule writing ``action_value`` ``[*B, n, A]``.
        gamma: discount (0.95 in the paper).
        loss_function: ``"smooth_l1"`` (Huber, default), ``"l2"`` or ``"l1"``.
        target: one of ``"boltzmann"``, ``"double"``, ``"max"``.
        temperature: Boltzmann temperature for ``target="boltzmann"``.
        selector: a :class:`~gamfq_trl.modules.BoltzmannActionSelector` whose (annealed)
            temperature the target uses at every call, instead of ``temperature``.
        relative_temperature: the temperature is relative to the per-agent std of Q over
            actions, as in :class:`~gamfq_trl.modules.BoltzmannActionSelector`.
        reward_scale: rewards are multiplied by this (kill rewards of 200 are large).
        delay_value: keep a target network (default ``True``).
        gate_prior_coef: weight of the KL budget on the gate (0: off).
        gate_prior: the budget's keep probability ``p`` in ``(0, 1)``.
        gate_score_coef: weight of the score-function term (0: off).
        gate_warmup: exploration-schedule fraction before which the gate terms carry no
            gradient (0: never held back).
        reuse_mean_action: read the stored acting mean action on ``s`` and draw one for
            both passes on ``s'`` (above); raises ``ValueError`` when the network's mean
            action cannot be taken as given (:func:`network_given`).
        share_next_mean_action: the online pass on ``s'`` takes the target pass's ``a~'``
            (above).
        advantage_learning: the action-gap coefficient ``alpha`` in ``[0, 1)`` (above).
        group: sets the default keys to ``(group, ...)``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictSequential
        >>> from gamfq_trl.modules import MeanActionAggregator, QHead
        >>> g, n, k, a = "red", 4, 3, 5
        >>> qnet = TensorDictSequential(
        ...     MeanActionAggregator(group=g),
        ...     QHead(state_dim=6, n_actions=a, group=g, state_key=(g, "observation")))
        >>> loss = MeanFieldDQNLoss(qnet, group=g)
        >>> def step():
        ...     return {"observation": torch.randn(8, n, 6),
        ...             "prev_action": torch.eye(a)[torch.randint(a, (8, n))],
        ...             "neighbor_index": torch.randint(n, (8, n, k)),
        ...             "neighbor_mask": torch.ones(8, n, k, dtype=torch.bool),
        ...             "mask": torch.ones(8, n, dtype=torch.bool)}
        >>> td = TensorDict({g: {**step(), "action": torch.randint(a, (8, n))},
        ...     "next": {g: {**step(), "reward": torch.randn(8, n, 1),
        ...                  "terminated": torch.zeros(8, n, 1, dtype=torch.bool)}}}, [8])
        >>> out = loss(td)
        >>> out["loss"].backward()
        >>> sorted(out.keys()) == sorted(loss.out_keys)
        True
        >>> sorted(out.keys())
        ['loss', 'mean_q', 'target_mean']
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys this loss reads; change them with :meth:`set_keys`.

        Attributes:
            action_value: ``[*B, n, A]`` written by the Q network.
            action: ``[*B, n]`` int64 action taken.
            reward: ``[*B, n, 1]`` read under ``"next"``.
            terminated: ``[*B, n, 1]`` read under ``"next"``.
            mask: ``[*B, n]`` alive when acting; masks the loss.
            priority: where the per-agent squared TD error is written.
            gate_logit: ``[*B, n, K]`` keep minus drop logit (for ``gate_prior_coef``).
            gate_log_prob: ``[*B, n, K]`` log-probability of the sampled gate (for
                ``gate_score_coef``).
            neighbor_mask: ``[*B, n, K]`` real neighbour slots (for ``gate_prior_coef``).
            discount: ``[*B, n, 1]`` read under ``"next"`` when present: the discount of the
                bootstrap term (``gamma^k`` for the k-step transitions of
                :func:`~gamfq_trl.training.nstep.n_step_transitions`); else ``gamma``.
            mean_action: ``[*B, n, A]`` the mean action the agents acted with (read with
                ``reuse_mean_action=True``).
        """

        action_value: NestedKey = ("agents", "action_value")
        action: NestedKey = ("agents", "action")
        reward: NestedKey = ("agents", "reward")
        terminated: NestedKey = ("agents", "terminated")
        mask: NestedKey = ("agents", "mask")
        priority: NestedKey = ("agents", "td_error")
        gate_logit: NestedKey = ("agents", "gate_logit")
        gate_log_prob: NestedKey = ("agents", "gate_log_prob")
        neighbor_mask: NestedKey = ("agents", "neighbor_mask")
        discount: NestedKey = ("agents", "discount")
        mean_action: NestedKey = ("agents", "mean_action")

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0
    network_attr = "q_network"
    q_network: TensorDictModuleBase
    q_network_params: TensorDictParams
    target_q_network_params: TensorDictParams

    def __init__(
        self,
        q_network: TensorDictModuleBase,
        *,
        gamma: float = 0.95,
        loss_function: str = "smooth_l1",
        target: str = "boltzmann",
        temperature: float = 1.0,
        selector: BoltzmannActionSelector | None = None,
        reward_scale: float = 1.0,
        relative_temperature: bool = True,
        delay_value: bool = True,
        gate_prior_coef: float = 0.0,
        gate_prior: float = 0.1,
        gate_score_coef: float = 0.0,
        gate_warmup: float = 0.0,
        reuse_mean_action: bool = False,
        share_next_mean_action: bool = False,
        advantage_learning: float = 0.0,
        group: str | None = None,
    ) -> None:
        super().__init__()
        if target not in TARGETS:
            raise ValueError(f"target={target!r} is not one of {TARGETS}")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma={gamma} must be in [0, 1]")
        if loss_function not in ("smooth_l1", "l2", "l1"):
            raise ValueError(f"loss_function={loss_function!r} must be smooth_l1, l2 or l1")
        if not 0.0 < gate_prior < 1.0:
            raise ValueError(f"gate_prior={gate_prior} must be in (0, 1)")
        if gate_prior_coef < 0 or gate_score_coef < 0:
            raise ValueError("gate_prior_coef and gate_score_coef must be >= 0")
        if not gate_warmup >= 0.0:
            raise ValueError(f"gate_warmup={gate_warmup} must be >= 0")
        if not 0.0 <= advantage_learning < 1.0:
            raise ValueError(f"advantage_learning={advantage_learning} must be in [0, 1)")
        self.advantage_learning = float(advantage_learning)
        self.delay_value = delay_value
        self.gate_prior_coef = gate_prior_coef
        self.gate_prior = gate_prior
        self.gate_score_coef = gate_score_coef
        self.gate_warmup = float(gate_warmup)
        self.gate_active = self.gate_warmup <= 0.0  # set by set_progress
        self.convert_to_functional(q_network, "q_network", create_target_params=delay_value)
        self.gamma = gamma
        self.loss_function = loss_function
        self.target = target
        # a plain attribute holder, so the selector is not registered as a sub-module
        self._follow: tuple[BoltzmannActionSelector, ...] = (selector,) if selector else ()
        self._temperature = float(temperature)
        self.relative_temperature = relative_temperature
        self.reward_scale = reward_scale
        if group is not None:
            self._set_group_keys(group)
        self.loss_mask_key = None  # we mask explicitly with the acting step's alive mask
        self.reuse_mean_action = bool(reuse_mean_action)
        self.share_next_mean_action = bool(share_next_mean_action) or self.reuse_mean_action
        # (mean-action key, the network without the modules writing it): a plain tuple, so
        # the shared sub-modules are not registered twice
        self._given: tuple[NestedKey, TensorDictSequential] | None = None
        self._ranking: tuple[tuple, TensorDictSequential | None] | None = None
        if self.reuse_mean_action:
            self._network_given_mean_action()  # fail here if it cannot be taken as given

    def _network_given_mean_action(self) -> TensorDictSequential:
        """The Q network without its mean-action modules (:func:`network_given`), for the
        current ``mean_action`` key."""
        key = self.tensor_keys.mean_action
        if self._given is None or self._given[0] != key:
            self._given = (key, network_given(self.q_network, key))
        return self._given[1]

    def _next_ranking_network(self) -> TensorDictSequential | None:
        """:func:`value_given` of the Q network for the current keys (cached)."""
        keys = (self.tensor_keys.mean_action, self.tensor_keys.action_value)
        if self._ranking is None or self._ranking[0] != keys:
            self._ranking = (keys, value_given(self.q_network, *keys))
        return self._ranking[1]

    def set_progress(self, fraction: float) -> None:
        """Turn the gate terms' gradient on once ``fraction >= gate_warmup`` (called by
        :meth:`~gamfq_trl.algorithms.base.GroupAgent.set_progress` with the exploration
        schedule's fraction; it depends only on the episode count, so a resumed run gets
        the same state)."""
        self.gate_active = float(fraction) >= self.gate_warmup

    @property
    def temperature(self) -> float:
        """The Boltzmann target's temperature: the selector's, when one was given."""
        return self._follow[0].temperature if self._follow else self._temperature

    @temperature.setter
    def temperature(self, value: float) -> None:
        if self._follow:
            raise ValueError("this loss follows its selector's temperature; set it there")
        self._temperature = float(value)

    @property
    def out_keys(self) -> list[str]:
        """The entries :meth:`forward` returns (``loss_gate_*`` when the gate terms are on)."""
        keys = ["loss", "mean_q", "target_mean"]
        if self.gate_prior_coef > 0:
            keys.append("loss_gate_prior")
        if self.gate_score_coef > 0:
            keys.append("loss_gate_score")
        return keys

    @out_keys.setter
    def out_keys(self, value: list[str]) -> None:
        pass  # fixed by the options; LossModule's constructor assigns None

    def make_value_estimator(
        self, value_type: ValueEstimators | None = None, **hyperparams
    ) -> MeanFieldDQNLoss:
        """Build the value estimator: ``ValueEstimators.TD0`` (the only one; the next value
        is always this loss's one-step Boltzmann / double / max value). ``gamma`` defaults
        to the loss's and, when given, replaces it.

        Example:
            >>> from tensordict.nn import TensorDictModule
            >>> from torchrl.objectives import ValueEstimators
            >>> net = TensorDictModule(torch.nn.Linear(3, 4), [("red", "observation")],
            ...     [("red", "action_value")])
            >>> loss = MeanFieldDQNLoss(net, group="red")
            >>> loss.make_value_estimator(ValueEstimators.TD0, gamma=0.9).gamma
            0.9
            >>> loss.make_value_estimator(ValueEstimators.GAE)
            Traceback (most recent call last):
            ...
            NotImplementedError: MeanFieldDQNLoss supports value_type TD0 only, got GAE
        """
        value_type = self.default_value_estimator if value_type is None else value_type
        if value_type != ValueEstimators.TD0:
            name = getattr(value_type, "name", value_type)
            raise NotImplementedError(f"MeanFieldDQNLoss supports value_type TD0 only, got {name}")
        gamma = float(hyperparams.pop("gamma", self.gamma))
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma={gamma} must be in [0, 1]")
        self.gamma = gamma
        self.value_type = value_type
        self._value_estimator = DiscountedTD0Estimator(
            gamma=gamma, value_network=None, discount_key=self.tensor_keys.discount, **hyperparams
        )
        self._forward_value_estimator_keys()
        return self

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        est = self._value_estimator
        if est is not None:
            keys = self.tensor_keys
            est.set_keys(reward=keys.reward, terminated=keys.terminated, done=keys.terminated)
            est.discount_key = keys.discount

    def _q_values(self, td: TensorDictBase, params: TensorDictBase) -> torch.Tensor:
        return self._run_network(td, params).get(self.tensor_keys.action_value)

    @property
    def in_keys(self) -> list[NestedKey]:
        """The keys a replay entry needs (the optional n-step ``discount`` included, and the
        acting ``mean_action`` with ``reuse_mean_action``)."""
        keys = [*super().in_keys, ("next", self.tensor_keys.discount)]
        if self.reuse_mean_action:
            keys.append(self.tensor_keys.mean_action)
        return keys

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Return ``{"loss", "mean_q", "target_mean"}`` (plus ``loss_gate_*`` when the gate
        terms are on) for a batch of env steps."""
        given = None
        if self.reuse_mean_action:
            given = self._network_given_mean_action()
            if tensordict.get(self.tensor_keys.mean_action, None) is None:
                raise KeyError(
                    f"MeanFieldDQNLoss(reuse_mean_action=True) reads the acting mean action "
                    f"{self.tensor_keys.mean_action} from the transition; keep it in the replay "
                    "entry (loss.in_keys lists it) or build the loss with reuse_mean_action=False"
                )
        out = self._run_network(tensordict, self.q_network_params, given)
        q = out.get(self.tensor_keys.action_value)
        action = tensordict.get(self.tensor_keys.action)
        chosen = q.gather(-1, action.unsqueeze(-1))  # [*B, n, 1]
        next_td = tensordict.get("next")
        with torch.no_grad():
            target_params = (
                self.target_q_network_params if self.delay_value else self.q_network_params
            )
            next_target = self._run_network(next_td, target_params)
            next_q_target = next_target.get(self.tensor_keys.action_value)
            if self.target == "max":
                value = next_q_target.max(-1, keepdim=True).values
            else:
                # the online pass on s' takes the target pass's draw of a~' (one draw of the
                # next mean field for the policy and the value, as in MF-Q's v(s')), so it
                # skips the mean-action modules (GAMFQ's attention: :func:`value_given`)
                ranking = self._next_ranking_network() if self.share_next_mean_action else None
                if ranking is None:
                    next_q = self._q_values(next_td, self.q_network_params)
                else:
                    shared = next_td.copy()
                    key = self.tensor_keys.mean_action
                    shared.set(key, next_target.get(key))
                    next_q = self._run_network(shared, self.q_network_params, ranking).get(
                        self.tensor_keys.action_value
                    )
                temperature = self.temperature if self.target == "boltzmann" else 0.0
                probs = boltzmann_probs(next_q, temperature, relative=self.relative_temperature)
                value = (probs * next_q_target).sum(-1, keepdim=True)
            # what the TD(0) estimator reads: the scaled reward, the flags, the discount
            keys = self.tensor_keys
            view = TensorDict(batch_size=next_td.batch_size, device=next_td.device)
            view.set(("next", keys.reward), next_td.get(keys.reward) * self.reward_scale)
            view.set(("next", keys.terminated), next_td.get(keys.terminated))
            discount = next_td.get(keys.discount, None)
            if discount is not None:
                view.set(("next", keys.discount), discount)
            target = self.value_estimator.value_estimate(view, next_value=value)
            if self.advantage_learning > 0:
                # advantage learning (Bellemare et al. 2016): y - alpha (max_b Q(s, b) - Q(s, a)).
                # Q_k is the online pass on s (detached) rather than a third, target pass
                target = target - self.advantage_learning * (
                    q.detach().max(-1, keepdim=True).values - chosen.detach()
                )
        mask = tensordict.get(self.tensor_keys.mask).unsqueeze(-1)
        tensordict.set(
            self.tensor_keys.priority, (chosen - target).detach().pow(2) * mask, inplace=True
        )
        per_agent = distance_loss(chosen, target, self.loss_function)  # [*B, n, 1]
        loss = self._reduce_loss(per_agent, mask=mask.expand_as(per_agent), reduction="mean")
        denom = mask.sum().clamp_min(1)
        result = {
            "loss": loss,
            "mean_q": (chosen.detach() * mask).sum() / denom,
            "target_mean": (target * mask).sum() / denom,
        }
        if self.gate_prior_coef > 0:
            result["loss_gate_prior"] = self.gate_prior_coef * self._gate_prior(out, mask)
        if self.gate_score_coef > 0:
            result["loss_gate_score"] = self.gate_score_coef * self._gate_score(
                out, per_agent.detach(), mask, denom
            )
        if not self.gate_active:  # warm-up: logged, but not trained on
            for key in ("loss_gate_prior", "loss_gate_score"):
                if key in result:
                    result[key] = result[key].detach()
        return TensorDict(result, [])

    def _gate_prior(self, out: TensorDictBase, mask: torch.Tensor) -> torch.Tensor:
        """Mean ``KL(Bernoulli(sigmoid(logit)) || Bernoulli(p))`` over the real slots."""
        logit = out.get(self.tensor_keys.gate_logit)
        slots = out.get(self.tensor_keys.neighbor_mask) & mask
        log_keep, log_drop = F.logsigmoid(logit), F.logsigmoid(-logit)
        p = self.gate_prior
        kl = log_keep.exp() * (log_keep - math.log(p)) + log_drop.exp() * (
            log_drop - math.log1p(-p)
        )
        return (kl * slots).sum() / slots.sum().clamp_min(1)

    def _gate_score(
        self, out: TensorDictBase, per_agent: torch.Tensor, mask: torch.Tensor, denom: torch.Tensor
    ) -> torch.Tensor:
        """REINFORCE surrogate: mean over alive agents of the normalised TD loss times the
        log-probability of the agent's sampled gate."""
        log_prob = out.get(self.tensor_keys.gate_log_prob).sum(-1, keepdim=True)  # [*B, n, 1]
        mean = (per_agent * mask).sum() / denom
        std = (((per_agent - mean) * mask).pow(2).sum() / denom).sqrt()
        advantage = (per_agent - mean) / (std + 1e-8)
        return (advantage * log_prob * mask).sum() / denom
