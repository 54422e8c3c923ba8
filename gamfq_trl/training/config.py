"""Hydra structured-config schema for the ``train`` group (unknown keys and wrong types are
rejected by Hydra before anything runs)."""

from __future__ import annotations

from dataclasses import dataclass, field, make_dataclass
from typing import Any

from hydra.core.config_store import ConfigStore


@dataclass
class TrainConfig:
    """Training schedule.

    Attributes:
        episodes: episodes to train (summed over the ``num_envs`` worlds).
        steps_per_batch: world steps per collector batch (each world steps this many times).
        batch_size: world steps per mini-batch (each holds every agent of every group).
        replay_ratio: mini-batches per collected world step times ``batch_size`` (2 as in the
            reference schedule: ~2 x new transitions / batch).
        buffer_size: replay capacity in world steps (3200 x 25 agents ~ the code's 80k).
        warmup_steps: world steps collected before the first update.
        exploration_episodes: episodes over which exploration decays to its end value.
        checkpoint_every: episodes between checkpoints (0: only at the end).
        resume: a run directory to continue (its checkpoints/last.pt, or last.prev.pt when
            last.pt is missing or unreadable); rows logged after the checkpoint are dropped.
        init_from: a run directory (its ``checkpoints/final.pt``, else ``last.pt``) or a
            ``.pt`` checkpoint whose networks this run starts from, with a fresh optimizer
            and schedule (same algorithm and network options; a battle run can start a
            Battle-Gathering one: the food's view channels get zero weights). Ignored by a
            resumed run, whose own weights continue. See
            :mod:`gamfq_trl.training.warm_start`.
        checkpoint_buffer: store the replay buffers in last.pt (needed for an exact resume;
            without them a resumed run refills its buffers from empty).
        threads: torch CPU threads (0 keeps torch's default). One is fastest for these small
            networks on few cores (torch's default ran a workload 17x slower here).
        eval_every: episodes between evaluations against fixed opponents (0: never); the
            best evaluation score keeps ``checkpoints/best.pt``.
        eval_rounds: greedy rounds per opponent per evaluation (half on each side).
        eval_opponents: fixed opponents to evaluate against (``random``, ``chaser``,
            ``scripted``).
        eval_num_envs: worlds played in parallel during evaluation.
        opponent_pool: past snapshots kept per group as self-play opponents (0: off).
        pool_every: episodes between snapshots.
        pool_probability: chance that a collector batch is played against a snapshot (the
            group played by the snapshot does not learn from that batch).
        pool_from: other runs' checkpoints (``.pt`` files, or run directories for all their
            ``epNNNNN.pt`` snapshots) whose policies join the pool as fixed members for the
            whole run, e.g. another seed's lineage (works with ``opponent_pool=0`` too); see
            :mod:`gamfq_trl.training.pool_from`.
        snapshot_every: episodes between small policy snapshots ``checkpoints/epNNNNN.pt``
            (networks and optimizers, no run state; 0: none), to score a run's learning curve
            afterwards against any opponent (``scripts/faceoff.py RUN OPP --which ep00100``).
        n_step: length of the returns in the replay transitions (1: one-step TD targets;
            see :mod:`gamfq_trl.training.nstep`). Off-policy algorithms only.
        shared_network: one network plays and learns for both (symmetric) groups, from both
            teams' transitions (battle tasks only); ``null`` (default): on for the battle
            tasks, off for predator_prey. With an opponent pool, a batch played against a
            snapshot trains the shared network from the live side only.
        joint_acting: with ``shared_network``, act for both groups in one policy pass
            (:class:`~gamfq_trl.training.sharing.JointActing`: ~1.5x faster acting here, the
            same policy in distribution but another random stream, so a seed's run differs
            from the per-group one). Off by default: the documented results were trained
            with one pass per group (docs/benchmarks.md).
        eval_weights: the weights the greedy policy plays with outside training (in-training
            evaluation, ``best.pt`` selection, later face-offs): ``online`` or ``target`` (the
            soft-updated target network, a Polyak average of the online weights); see
            :mod:`gamfq_trl.training.weights`.
        average_last: at the end, write ``checkpoints/averaged.pt``, the mean of the
            networks of the last N snapshots (needs ``snapshot_every`` > 0; 0: none; skipped
            when the run made no snapshot); play it with ``--which averaged``. See :func:`gamfq_trl.training.weights.average_snapshots`.
        team_reward: fraction of each agent's learning reward replaced by its team's mean
            reward at that step (0: the paper's individual rewards); see
            :mod:`gamfq_trl.training.team_reward`.
        flee_shaping: potential-based shaping that pays predator-prey's prey for distance
            from the nearest predator, as a fraction of the group's largest event reward
            (0: the env's rewards); see :mod:`gamfq_trl.training.shaping`.
        chase_shaping: the same for every attacking group (predators, battle teams), paid
            for closing on the nearest enemy.
        flee_reward: a dense distance reward for predator-prey's prey, as a fraction of the
            group's largest event reward at distance R or more (0 once caught; 0: off). Unlike
            the shaping it changes the task, and widens the gaps between the moves' values.
        chase_reward: the same for every attacking group: minus the fraction at distance R
            or more from the nearest enemy, 0 in contact.
        fixed_opponents: a diagnostic, off by default (``{}``: pure self-play): group ->
            fixed team (``random``, ``chaser``, ``scripted``, or a trained run's checkpoint /
            run directory, or a list of these: one drawn per collector batch) that plays that
            group for the whole run; it does not learn, the other group learns against it. See
            :mod:`gamfq_trl.training.fixed_opponents`.
        population: self-play lineages per group (1: plain self-play). With ``N > 1`` each
            group has ``N`` lineages (own networks, optimizer, replay buffer); one per group,
            drawn for every collector batch, plays and learns, so every lineage meets every
            lineage of the other group. Lineage 0 is the run's result (``final.pt``); the
            others are ``checkpoints/lineage<k>.pt``. Not with a shared network, an opponent
            pool, fixed opponents or a warm start. See :mod:`gamfq_trl.training.population`.
        alternate_every: the groups take turns to learn, ``alternate_every`` episodes each
            (0: all learn all the time, the default): while one group learns, the others
            play with weights that do not change, so the learner meets a partner that
            stands still (the fixed-partner runs of docs/learning.md transfer, self-play
            does not). The turn is set by the episodes done before each collector batch
            (the task's first group first); each record names it (``learning_group``).
            Still self-play: every group learns, in turn. Not with a shared network, an
            opponent pool or fixed opponents.
    """

    episodes: int = 400
    steps_per_batch: int = 100
    batch_size: int = 32
    replay_ratio: float = 2.0
    buffer_size: int = 3200
    warmup_steps: int = 200
    exploration_episodes: int = 30
    checkpoint_every: int = 50
    resume: str | None = None
    init_from: str | None = None
    checkpoint_buffer: bool = True
    threads: int = 1
    eval_every: int = 50
    eval_rounds: int = 20
    eval_opponents: list[str] = field(default_factory=lambda: ["random", "chaser", "scripted"])
    eval_num_envs: int = 10
    opponent_pool: int = 0
    pool_every: int = 20
    pool_probability: float = 0.5
    pool_from: list[str] = field(default_factory=list)
    shared_network: bool | None = None
    joint_acting: bool = False
    n_step: int = 1
    team_reward: float = 0.0
    flee_shaping: float = 0.0
    chase_shaping: float = 0.0
    flee_reward: float = 0.0
    chase_reward: float = 0.0
    eval_weights: str = "target"
    average_last: int = 0
    snapshot_every: int = 50
    fixed_opponents: dict[str, Any] = field(default_factory=dict)
    population: int = 1
    alternate_every: int = 0


def algo_schema(name: str) -> type:
    """The Hydra schema of algorithm ``name``: its config dataclass plus the ``name`` key.

    The YAMLs in ``conf/algo/`` start from it (``defaults: [base_<name>, _self_]``) and hold
    only what differs, so every option is typed and documented once, in the dataclass."""
    from gamfq_trl.algorithms import get_algorithm

    cls = get_algorithm(name).CONFIG
    return make_dataclass(
        f"{cls.__name__}Schema_{name}",
        [("name", str, field(default=name))],
        bases=(cls,),
    )


def register_configs() -> None:
    """Register the schemas with Hydra's ConfigStore (call before ``hydra.main`` runs):
    ``train/base_train`` and ``algo/base_<name>`` for every algorithm."""
    from gamfq_trl.algorithms import ALGORITHMS

    store = ConfigStore.instance()
    store.store(group="train", name="base_train", node=TrainConfig)
    for name in ALGORITHMS:
        store.store(group="algo", name=f"base_{name}", node=algo_schema(name))
