"""Self-play training, top to bottom: env -> agents -> collector -> replay -> losses.

Both groups run the same algorithm with their own networks, optimizers and target networks,
and both learn. One collector drives one policy that is the sequence of the groups' policies.

The file reads in order: the config checks and builders (:func:`validate_config`,
:func:`build_agents`, ...), one optimisation step (:func:`update`) and all of a batch's
(:func:`learn`), then :func:`train`, whose stages are :class:`SelfPlayTraining`'s methods:
set-up (``__init__``), collection -> replay (:func:`extend_buffers`), :func:`learn`,
per-episode records (:meth:`~SelfPlayTraining.log_episodes`), evaluation
(:meth:`~SelfPlayTraining.evaluate`), the next batch's set-up
(:meth:`~SelfPlayTraining.next_batch`) and checkpoints (:meth:`~SelfPlayTraining.checkpoint`).
"""

from __future__ import annotations

import math
import random
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, TransformedEnv
from tqdm.auto import tqdm

from gamfq_trl.algorithms import GroupAgent, build_agent, get_algorithm, make_config
from gamfq_trl.algorithms.base import group_discount
from gamfq_trl.envs import make_env, make_task
from gamfq_trl.training.checkpoint import (
    CHECKPOINT_DIR,
    agents_state,
    load_agents,
    previous_path,
    read_last_checkpoint,
    restore_rng,
    save_checkpoint,
)
from gamfq_trl.training.episode_stats import EpisodeLog, EpisodeTracker
from gamfq_trl.training.evaluate import FIXED_OPPONENTS, evaluate_against_fixed
from gamfq_trl.training.fixed_opponents import (
    FixedMixture,
    check_fixed_opponents,
    fixed_opponent_policies,
)
from gamfq_trl.training.logging import make_logger
from gamfq_trl.training.nstep import n_step_transitions
from gamfq_trl.training.opponent_pool import OpponentPool, SwitchablePolicy
from gamfq_trl.training.pool_from import pool_checkpoints, pool_members
from gamfq_trl.training.population import (
    Population,
    check_population,
    lineage_name,
    reject_clashes,
)
from gamfq_trl.training.run_state import (
    StopSignals,
    TrainingInterrupted,
    capture_run_state,
    restore_run_state,
    trim_logs,
)
from gamfq_trl.training.shaping import distance_shaping, shaping_roles
from gamfq_trl.training.sharing import (
    SYMMETRIC_TASKS,
    acting_policy,
    share_network,
    swap_groups,
)
from gamfq_trl.training.team_reward import mix_team_reward
from gamfq_trl.training.warm_start import init_from_checkpoint, resolve_init_checkpoint
from gamfq_trl.training.weights import EVAL_WEIGHTS, average_snapshots, snapshot_files


def validate_config(cfg: DictConfig) -> None:
    """Fail fast, before any env or network is built, on options that cannot work."""
    t = cfg.train
    for name in ("episodes", "steps_per_batch", "batch_size", "buffer_size"):
        if int(t[name]) <= 0:
            raise ValueError(f"train.{name}={t[name]} must be > 0")
    if float(t.replay_ratio) < 0:
        raise ValueError(f"train.replay_ratio={t.replay_ratio} must be >= 0")
    if int(t.checkpoint_every) < 0:
        raise ValueError(
            f"train.checkpoint_every={t.checkpoint_every} must be >= 0 (0: only at the end)"
        )
    if cfg.device not in ("cpu", "cuda") and not str(cfg.device).startswith("cuda:"):
        raise ValueError(f"device={cfg.device!r} must be cpu, cuda or cuda:N")
    if str(cfg.device).startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device={cfg.device!r} requested but no CUDA device is available")
    for opp in t.eval_opponents:
        if opp not in FIXED_OPPONENTS:
            raise ValueError(f"train.eval_opponents has {opp!r}; allowed: {list(FIXED_OPPONENTS)}")
    if int(t.n_step) < 1:
        raise ValueError(f"train.n_step={t.n_step} must be >= 1 (1: one-step TD targets)")
    if int(t.n_step) > 1 and "n_step" in cfg.algo:
        raise ValueError(
            f"train.n_step={t.n_step} sets the returns of replay transitions; "
            f"algo={cfg.algo.name} learns on-policy: set algo.n_step instead"
        )
    for name in ("eval_every", "opponent_pool", "snapshot_every", "average_last"):
        if int(t[name]) < 0:
            raise ValueError(f"train.{name}={t[name]} must be >= 0 (0 disables)")
    if int(t.eval_every) and (int(t.eval_rounds) < 2 or int(t.eval_num_envs) < 1):
        raise ValueError(
            f"train.eval_rounds={t.eval_rounds} must be >= 2 (both sides) and "
            f"train.eval_num_envs={t.eval_num_envs} >= 1"
        )
    if t.pool_from:
        pool_checkpoints(list(t.pool_from))  # a missing entry fails before anything is built
    if int(t.opponent_pool) and int(t.pool_every) < 1:
        raise ValueError(f"train.pool_every={t.pool_every} must be >= 1")
    if int(t.average_last) and not int(t.snapshot_every):
        raise ValueError(
            f"train.average_last={t.average_last} averages snapshots: set train.snapshot_every "
            "> 0 too"
        )
    if t.eval_weights not in EVAL_WEIGHTS:
        raise ValueError(
            f"train.eval_weights={t.eval_weights!r} is not allowed; expected one of "
            f"{list(EVAL_WEIGHTS)}"
        )
    if not 0.0 <= float(t.team_reward) <= 1.0:
        raise ValueError(
            f"train.team_reward={t.team_reward} must be in [0, 1] (0: individual rewards)"
        )
    if not 0.0 <= float(t.pool_probability) <= 1.0:
        raise ValueError(f"train.pool_probability={t.pool_probability} must be in [0, 1]")
    if t.init_from and not t.resume:
        resolve_init_checkpoint(t.init_from)  # a missing file fails before anything is built
    get_algorithm(cfg.algo.name)
    algo = make_config(cfg.algo.name, algo_options(cfg))
    task = make_task(**env_options(cfg))  # the env options (NaN rewards, agents that do not fit)
    per_group = {
        o: dict(getattr(algo, o, None) or {})
        for o in ("group_gamma", "group_epsilon_end", "group_advantage_learning")
    }
    group_gamma, group_epsilon = per_group["group_gamma"], per_group["group_epsilon_end"]
    for option, values in per_group.items():
        unknown = sorted(set(values) - set(task.groups))
        if unknown:
            raise ValueError(
                f"algo.{option} names {unknown}, not groups of task {task.name!r} "
                f"(groups {list(task.groups)})"
            )
    if group_gamma and int(t.n_step) > 1:
        raise ValueError(
            f"algo.group_gamma={group_gamma} with train.n_step={t.n_step}: n-step returns use "
            "one discount; use train.n_step=1"
        )
    if group_epsilon and use_shared_network(cfg):
        raise ValueError(
            f"algo.group_epsilon_end={group_epsilon} with a network shared by both groups "
            "(train.shared_network, on by default for battle tasks): one selector plays for "
            "both; use algo.epsilon_end or train.shared_network=false"
        )
    group_gaps = per_group["group_advantage_learning"]
    if group_gaps and use_shared_network(cfg):
        raise ValueError(
            f"algo.group_advantage_learning={group_gaps} with a network shared by both groups "
            "(train.shared_network): one loss learns for both; use algo.advantage_learning "
            "or train.shared_network=false"
        )
    shaping_roles(task, float(t.flee_shaping), float(t.chase_shaping))
    shaping_roles(task, float(t.flee_reward), float(t.chase_reward), kind="reward")
    check_fixed_opponents(
        dict(t.get("fixed_opponents") or {}),
        list(task.groups),
        use_shared_network(cfg),
        bool(int(t.opponent_pool) or t.pool_from),
    )
    check_alternation(
        int(t.alternate_every),
        use_shared_network(cfg),
        bool(int(t.opponent_pool) or t.pool_from),
        bool(t.get("fixed_opponents")),
    )
    check_population(
        int(t.population),
        use_shared_network(cfg),
        bool(int(t.opponent_pool) or t.pool_from),
        bool(t.get("fixed_opponents")),
        bool(t.init_from) and not t.resume,
    )


def check_alternation(every: int, shared_network: bool, pool: bool, fixed: bool) -> None:
    """One-line errors for a ``train.alternate_every`` that cannot work with the others."""
    if every < 0:
        raise ValueError(f"train.alternate_every={every} must be >= 0 (0: every group learns)")
    if every:
        reject_clashes(f"train.alternate_every={every}", shared_network, pool, fixed)


def learning_group(groups: list[str], episodes: int, every: int) -> str | None:
    """``train.alternate_every``: the one group that learns after ``episodes`` episodes (the
    groups take turns of ``every`` episodes, in the task's order), or ``None`` (``every=0``:
    all learn)."""
    return groups[(episodes // every) % len(groups)] if every else None


def snapshot_name(episode: int) -> str:
    """File name of the policy snapshot kept at ``episode`` (``train.snapshot_every``); load
    it with ``scripts/faceoff.py RUN OPP --which ep<episode>``."""
    return f"ep{episode:05d}.pt"


def use_shared_network(cfg: DictConfig) -> bool:
    """``train.shared_network``, with ``null`` (the default) meaning: on for tasks whose two
    groups are the same agent type (battle tasks). With an opponent pool, a batch played
    against a snapshot trains the shared network from the live side only."""
    choice = cfg.train.shared_network
    if choice is None:
        return cfg.env.task in SYMMETRIC_TASKS
    return bool(choice)


def algo_options(cfg: DictConfig) -> dict[str, Any]:
    """The algo group's options without its ``name``."""
    opts = OmegaConf.to_container(cfg.algo, resolve=True)
    opts.pop("name")
    return opts


def env_options(cfg: DictConfig) -> dict[str, Any]:
    """The env group's options as ``make_env`` keyword arguments."""
    opts = OmegaConf.to_container(cfg.env, resolve=True)
    if opts.get("seed") is None:  # env.seed: null (the default) follows the run's seed
        opts["seed"] = int(cfg.seed)
    return opts


def seed_everything(seed: int) -> None:
    """Seed Python, numpy and torch (CPU runs are then repeatable)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def build_agents(env: Any, cfg: DictConfig, device: torch.device) -> dict[str, GroupAgent]:
    """One agent per group, each with its own networks."""
    agents = {}
    for g in env.group_names:
        agent = build_agent(cfg.algo.name, env, g, algo_options(cfg))
        agent.loss.to(device)
        agent.policy.to(device)
        agents[g] = agent
    return agents


def set_learning_rate(
    agents: dict[str, GroupAgent] | list[GroupAgent], algo: Any, fraction: float
) -> None:
    """``algo.lr_end``: the learning rate ``fraction`` of the way from ``lr`` to ``lr_end``
    (``agents``: a group -> agent dict, or a list of agents)."""
    lr_end = algo.get("lr_end", None)
    if lr_end is None:
        return
    lr = float(algo.lr) + min(max(fraction, 0.0), 1.0) * (float(lr_end) - float(algo.lr))
    for agent in agents.values() if isinstance(agents, dict) else agents:
        if agent.optimizer is not None:
            for group in agent.optimizer.param_groups:
                group["lr"] = lr


def update(
    agents: dict[str, GroupAgent], samples, counters: dict[str, Any]
) -> dict[str, torch.Tensor]:
    """One gradient step per group (``samples``: one batch for all, or a dict per group),
    then the soft target update. The loss minimised is the sum of the ``loss*`` entries.

    Returns the detached loss terms (``"<group>/loss"``, ``"<group>/<term>"``) as tensors,
    without reading them on the host (no sync per mini-batch on a GPU): :func:`learn` reads
    all of a batch's values at once and checks them (:func:`log_updates`)."""
    out: dict[str, torch.Tensor] = {}
    for g, agent in agents.items():
        losses = agent.loss(samples[g] if isinstance(samples, dict) else samples)
        loss = sum(v for k, v in losses.items() if k.startswith("loss"))
        agent.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(agent.loss.parameters(), agent.grad_clip)
        agent.optimizer.step()
        if agent.target_updater is not None:
            agent.target_updater.step()
        out[f"{g}/loss"] = loss.detach()
        for k, v in losses.items():
            if k != "loss":
                out[f"{g}/{k}"] = v.detach()
    counters["updates"] += 1
    return out


def log_updates(
    results: list[dict[str, torch.Tensor]], counters: dict[str, Any]
) -> dict[str, float]:
    """The mean of each entry over ``results`` (the updates after one batch, the last one
    being update ``counters["updates"]``), read with one host transfer.

    Raises ``FloatingPointError`` naming the first update whose total loss of a group is not
    finite (the run stops before the next checkpoint, so the last good one is kept)."""
    entries = [(i, k, v) for i, res in enumerate(results) for k, v in res.items()]
    if not entries:
        return {}
    values = torch.stack([v for _, _, v in entries]).tolist()
    first = counters["updates"] - len(results) + 1
    for (i, k, _), val in zip(entries, values, strict=True):
        if k.endswith("/loss") and not math.isfinite(val):
            raise FloatingPointError(
                f"loss of group {k[: -len('/loss')]!r} is {val} at update {first + i} "
                f"(episode {counters['episodes']}); stopping, the last good checkpoint is kept"
            )
    sums: dict[str, float] = {}
    for (_, k, _), val in zip(entries, values, strict=True):
        sums[k] = sums.get(k, 0.0) + val / len(results)
    return sums


def learn(
    agents: dict[str, GroupAgent],
    batch,
    buffers: dict[str, TensorDictReplayBuffer],
    cfg: DictConfig,
    counters: dict[str, Any],
    players: list[str] | None = None,
) -> dict[str, float]:
    """All updates after one collected batch, averaged for logging.

    ``players``: the groups whose side of the batch is learned from (default: all; a group
    played by an opponent-pool snapshot is left out). A group that shares another's network
    updates that owner.

    Off-policy agents: ``replay_ratio * new steps / batch_size`` replay mini-batches once the
    buffer holds ``warmup_steps``. On-policy agents (MFAC): one pass over the fresh batch, as
    ``agent.n_step``-step transitions when that is > 1."""
    players = list(agents) if players is None else players
    played: dict[str, list[str]] = {}  # owner -> the groups that played it and learn
    for g in players:
        played.setdefault(agents[g].shared_with or g, []).append(g)
    owners = {o: agents[o] for o in played}
    off = {g: a for g, a in owners.items() if not a.on_policy}
    off = {g: a for g, a in off.items() if len(buffers[g]) >= int(cfg.train.warmup_steps)}
    on = {g: a for g, a in owners.items() if a.on_policy}
    results: list[dict[str, torch.Tensor]] = []
    if off:
        # a shared network gets one buffer entry per learning group and world step
        share = max(len(played[o]) for o in off)
        new_entries = batch.numel() * share
        n = math.ceil(float(cfg.train.replay_ratio) * new_entries / int(cfg.train.batch_size))
        for _ in range(n):
            results.append(update(off, {g: buffers[g].sample() for g in off}, counters))
    if on:
        n = {a.n_step for a in on.values()}.pop()  # one algorithm per run: one n
        # on-policy returns: cut from the fresh [worlds, time] batch before it is shuffled
        src = n_step_transitions(batch, list(agents), n, float(cfg.algo.gamma)) if n > 1 else batch
        whole = src.reshape(-1)
        parts = [whole] if any(o in played[o] for o in on) else []
        parts += [swap_groups(whole, o, g) for o in on for g in played[o] if g != o]
        flat = torch.cat(parts) if len(parts) > 1 else parts[0]
        order = torch.randperm(flat.numel(), device=flat.device)
        for idx in order.split(int(cfg.train.batch_size)):
            results.append(update(on, flat[idx], counters))
    return log_updates(results, counters)


def batch_stats(batch, agents: dict[str, GroupAgent]) -> dict[str, float]:
    """Policy entropy and attention keep-fraction over alive agents of a collected batch."""
    out: dict[str, float] = {}
    for g, agent in agents.items():
        alive = batch.get((g, "mask"))
        ent = batch.get((g, "action_entropy"), None)
        if ent is not None and alive.any():
            out[f"{g}/entropy"] = float(ent[alive].mean())
        for name, key in agent.stats_keys.items():
            val = batch.get(key, None)
            nmask = batch.get((g, "neighbor_mask"))
            if val is not None and nmask.any():
                out[f"{g}/{name}"] = float(val[nmask].float().mean())
    return out


def train(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any]:
    """Train both groups by self-play as configured; return the last episode's metrics."""
    return SelfPlayTraining(cfg, run_dir).run()


LEGACY_OPTIONS: dict[str, dict[str, Any]] = {
    "algo": {
        "share_next_mean_action": False,
        "gate_warmup": 0.0,
        "group_gamma": {},
        "group_epsilon_end": {},
        "view_hidden": None,
        "dueling": False,
        "advantage_learning": 0.0,
        "group_advantage_learning": {},
    },
    "env": {"slot_order": "column", "action_order": "group"},
}
"""Options added after runs were saved, with the value that reproduces how those runs
trained: a checkpoint whose config lacks one resumes only with that value
(``algo.share_next_mean_action=false``, the default, for a GAMFQ run started before
2026-12-17; ``algo.gate_warmup=0``, before 2026-12-18; ``algo.group_gamma={}``, before
2026-12-23; ``algo.group_epsilon_end={}``, before 2026-12-24; ``algo.dueling=false``, added on
2026-12-24; ``algo.advantage_learning=0`` and ``algo.group_advantage_learning={}``, added on
2026-12-24 (session 32); ``algo.view_hidden=null`` (twice ``algo.hidden``), before 2026-12-23; ``env.slot_order=column`` and ``env.action_order=group``,
added on 2026-12-24 (session 36)."""


def read_resume(cfg: DictConfig, run_dir: Path) -> tuple[Path, dict[str, Any] | None]:
    """The run directory and, with ``train.resume``, the checkpoint state to continue from
    (``last.pt``, or ``last.prev.pt`` when ``last.pt`` cannot be read). The resumed run must
    have this run's env and algo options."""
    if not cfg.train.resume:
        return run_dir, None
    run_dir = Path(cfg.train.resume)
    state, used = read_last_checkpoint(run_dir / CHECKPOINT_DIR)
    if used.name != "last.pt":  # an unreadable last.pt must not become last.prev.pt
        (run_dir / CHECKPOINT_DIR / "last.pt").unlink(missing_ok=True)
    saved = state["config"]
    size, saved_size = int(cfg.train.population), int(saved["train"].get("population", 1))
    if size != saved_size:
        raise ValueError(
            f"train.resume={run_dir}: it trained train.population={saved_size} lineages, this "
            f"run asks for {size}; resume with train.population={saved_size}"
        )
    for key in ("env", "algo"):
        mine = OmegaConf.to_container(cfg[key], resolve=True)
        theirs = {**LEGACY_OPTIONS.get(key, {}), **saved[key]}
        theirs = {k: v for k, v in theirs.items() if k in mine or k in saved[key]}
        if theirs != mine:
            missing = "<not set>"  # an option one side lacks differs even where the other is None
            diff = sorted(
                k for k in {*mine, *theirs} if mine.get(k, missing) != theirs.get(k, missing)
            )
            shown = ", ".join(f"{key}.{k}={theirs.get(k, missing)!r}" for k in diff[:4])
            raise ValueError(
                f"train.resume={run_dir}: its {key} config differs from this run's in "
                f"{', '.join(diff)}; resume with the same {key} options (it ran with {shown})"
            )
    return run_dir, state


def make_buffers(
    agents: dict[str, GroupAgent], t: DictConfig, device: torch.device
) -> dict[str, TensorDictReplayBuffer]:
    """One replay buffer per off-policy group that owns its network (``t``: the train
    options). An entry is one world step of one group, only the keys its loss reads (so a
    group can sit out batches it played as a snapshot)."""
    return {
        g: TensorDictReplayBuffer(
            storage=LazyTensorStorage(int(t.buffer_size), device=device),
            batch_size=int(t.batch_size),
        )
        for g, a in agents.items()
        if not a.on_policy and a.shared_with is None
    }


def extend_buffers(
    buffers: dict[str, TensorDictReplayBuffer],
    agents: dict[str, GroupAgent],
    batch,
    learners: list[str],
    n_step: int,
    gamma: float,
) -> None:
    """Collection -> replay: add the ``learners``' side of a collected ``batch`` (as n-step
    transitions for ``n_step > 1``) to the buffer of the network each one plays; a group
    playing another's shared network is shown from the owner's side (:func:`swap_groups`)."""
    replay = batch
    if n_step > 1 and buffers:
        replay = n_step_transitions(batch, list(agents), n_step, gamma)
    for g in learners:
        owner = agents[g].shared_with or g
        if owner in buffers:
            steps = replay if owner == g else swap_groups(replay, owner, g)
            keys = agents[owner].loss.in_keys
            buffers[owner].extend(steps.reshape(-1).select(*keys, strict=False))


class SelfPlayTraining:
    """One self-play run, as stages; :func:`train` is ``SelfPlayTraining(cfg, run_dir).run()``.

    ``__init__`` sets the run up (env, agents, opponent pool, buffers, collector, logs, and the
    resumed state with ``train.resume``). :meth:`run` then, for every collected batch: puts the
    learners' transitions in the replay buffers (:func:`extend_buffers`), learns
    (:func:`learn`), logs each finished episode (:meth:`log_episodes`, which evaluates
    (:meth:`evaluate`) and keeps snapshots when due), prepares the next batch
    (:meth:`next_batch`: pool snapshot and opponent, exploration and learning-rate schedules)
    and writes ``last.pt`` when due (:meth:`checkpoint`); :meth:`finish` writes ``final.pt``
    and ``best.pt``.

    Args:
        cfg: the composed training config (``conf/config.yaml``).
        run_dir: where the run writes (ignored with ``train.resume``: the resumed run's).
    """

    def __init__(self, cfg: DictConfig, run_dir: str | Path) -> None:
        validate_config(cfg)
        self.cfg = cfg
        t = cfg.train
        self.run_dir, resume_state = read_resume(cfg, Path(run_dir))
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.ckpt_dir = self.run_dir / CHECKPOINT_DIR
        self.config_dict = OmegaConf.to_container(cfg, resolve=True)
        device = torch.device(cfg.device)
        if t.threads:
            torch.set_num_threads(int(t.threads))

        # env, agents, one policy acting for every group
        seed_everything(int(cfg.seed))
        self.base_env = make_env(**env_options(cfg))
        self.shaping = shaping_roles(
            self.base_env.task, float(t.flee_shaping), float(t.chase_shaping)
        )
        self.distance_reward = shaping_roles(
            self.base_env.task, float(t.flee_reward), float(t.chase_reward), kind="reward"
        )
        agents = self._fresh_agents(device)
        # train.population: more lineages, built after the first (N = 1 draws nothing more)
        lineages = [agents] + [self._fresh_agents(device) for _ in range(int(t.population) - 1)]
        self.population = Population(
            lineages,
            lambda members: make_buffers(members, t, device),
            random.Random(int(cfg.seed) + 15485863),
        )
        # each group's discount (algo.group_gamma, else algo.gamma), for the shaping terms
        self.discounts = {g: group_discount(cfg.algo, g) for g in agents}
        self.agents = agents
        primers = [p for a in agents.values() for p in a.primers]
        # clones: the env expands its primers' specs to its batch, the agents keep pristine ones
        env = self.base_env
        if primers:
            env = TransformedEnv(env, Compose(*[p.clone() for p in primers]))
        switches = self.population.switches if len(lineages) > 1 else {}
        self.acting = {g: SwitchablePolicy(switches.get(g, a.policy)) for g, a in agents.items()}
        # train.fixed_opponents (a diagnostic): these groups are played by a fixed team
        self.fixed = fixed_opponent_policies(
            self.base_env, dict(t.get("fixed_opponents") or {}), seed=int(cfg.seed)
        )
        self._draw_fixed()
        self.pool = None
        if int(t.opponent_pool) > 0 or t.pool_from:
            fixed = pool_members(
                pool_checkpoints(list(t.pool_from or [])),
                lambda: self._fresh_agents(device),
                self.base_env.task.name,
                cfg.algo.name,
            )
            rng = random.Random(cfg.seed)
            self.pool = OpponentPool(
                self.acting, int(t.opponent_pool), float(t.pool_probability), rng, fixed
            )

        self.counters: dict[str, Any] = {"episodes": 0, "env_steps": 0, "updates": 0}
        self.counters.update(best_score=-math.inf, best_episode=0)
        if resume_state is None and t.init_from:
            start = init_from_checkpoint(t.init_from, agents, cfg.algo.name)
            print(
                f"warm start: networks of {start['checkpoint']} (task {start['task']}); "
                f"zero columns added to: {', '.join(start['widened']) or 'none'}",
                file=sys.stderr,
            )
        if resume_state is not None:
            load_agents(resume_state, agents)
            for k, members in enumerate(lineages[1:]):
                load_agents({"groups": resume_state["lineages"][k]}, members)
            if "population" in resume_state:
                self.population.load_state_dict(resume_state["population"])
            self.counters.update(resume_state["counters"])
            if self.pool is not None and "pool" in resume_state:
                self.pool.load_state_dict(resume_state["pool"])

        self._draw_lineages(draw=False)  # lineage 0 first; a resumed run: the saved draw
        self.collector = Collector(
            env,
            acting_policy({**self.acting, **self.fixed}, agents, bool(t.joint_acting)),
            frames_per_batch=int(t.steps_per_batch) * self.base_env.num_envs,
            total_frames=-1,
            env_device="cpu",
            policy_device=device,
            storing_device=device,
            auto_register_policy_transforms=False,
        )
        if resume_state is not None:
            trim_logs(self.run_dir, int(self.counters["episodes"]))  # each episode is logged once
        self.logger = make_logger(cfg, self.run_dir)
        self.history = EpisodeLog(self.run_dir / "episodes.jsonl")
        self.tracker = EpisodeTracker.from_env(self.base_env)
        self.last: dict[str, Any] = {}  # the last logged episode's record
        self.loss_log: dict[str, float] = {}  # the last batch's mean loss terms
        self.eval_log: dict[str, float] = {}  # the last evaluation's results
        self.start = time.time()
        if resume_state is not None:
            self._restore(resume_state)

    def _fresh_agents(self, device: torch.device) -> dict[str, GroupAgent]:
        """New agents as this run's are built (the network shared or not): the run's own, and
        the ones other runs' checkpoints are loaded into (``train.pool_from``)."""
        agents = build_agents(self.base_env, self.cfg, device)
        return share_network(agents, self.base_env) if use_shared_network(self.cfg) else agents

    def _restore(self, state: dict[str, Any]) -> None:
        """The resumed run's loop state (worlds, buffers, collector, ...) and RNG states."""
        if "run" in state:
            loop = restore_run_state(
                state["run"],
                self.collector,
                self.base_env,
                self.population.named_buffers(),
                self.tracker,
                self.pool,
                self.acting,
            )
            self.loss_log, self.eval_log, self.last = (
                loop["loss_log"],
                loop["eval_log"],
                loop["last"],
            )
            self.start -= loop["wall_time"]
        else:  # an older checkpoint without run state: not exact
            self.base_env.set_seed(int(self.cfg.seed) + 1000 * int(self.counters["episodes"]))
            self.collector.reset()
        restore_rng(state)  # last: building the collector and logger drew from them

    def run(self) -> dict[str, Any]:
        """Collect, learn, log and checkpoint until ``train.episodes``; return the last
        episode's record. SIGTERM / SIGINT save ``last.pt`` at the batch's end and raise
        :class:`TrainingInterrupted`."""
        t, counters = self.cfg.train, self.counters
        total, alternate = int(t.episodes), int(t.alternate_every)
        bar = tqdm(total=total, initial=counters["episodes"], desc="episodes", dynamic_ncols=True)
        self.set_progress()
        stop = StopSignals().install()  # SIGTERM / SIGINT: checkpoint at the batch end, then stop
        try:
            for batch in self.collector:
                if counters["episodes"] >= total:
                    break
                counters["env_steps"] += batch.numel()
                opponent = self.pool.opponent if self.pool is not None else None
                # neither a snapshot nor a fixed team learns, nor (train.alternate_every) a
                # group whose turn it is not
                turn = learning_group(list(self.agents), counters["episodes"], alternate)
                learners = [
                    g
                    for g in self.agents
                    if g != opponent and g not in self.fixed and turn in (None, g)
                ]
                n_step, gamma = int(t.n_step), float(self.cfg.algo.gamma)
                # what is learned from: the batch with team-mixed and distance-shaped rewards
                # (the logs keep the env's own rewards)
                signal = mix_team_reward(batch, list(self.agents), float(t.team_reward))
                signal = distance_shaping(
                    signal, self.base_env.task, self.shaping, self.discounts, self.distance_reward
                )
                extend_buffers(self.buffers, self.agents, signal, learners, n_step, gamma)
                losses = learn(self.agents, signal, self.buffers, self.cfg, counters, learners)
                self.loss_log = losses or self.loss_log
                pool_due, checkpoint_due = self.log_episodes(batch, opponent, bar, turn)
                self.next_batch(pool_due)
                done = counters["episodes"] >= total
                if checkpoint_due or done or stop.signum is not None:
                    self.checkpoint("last.pt")  # a batch boundary: a resumed run continues here
                if stop.signum is not None:
                    raise TrainingInterrupted(
                        f"stopped by {stop.name} after episode {counters['episodes']}: "
                        f"checkpoint saved to {self.ckpt_dir / 'last.pt'}; continue with "
                        f"train.resume={self.run_dir}",
                        stop.signum,
                    )
                if done:
                    break
        finally:
            stop.restore()
            bar.close()
            self.history.close()
            self.collector.shutdown()
        self.finish()
        return self.last

    def log_episodes(
        self, batch, opponent: str | None, bar: tqdm, turn: str | None = None
    ) -> tuple[bool, bool]:
        """Write a record for each episode that ended in ``batch`` (its metrics, the batch's
        losses and policy statistics, counters; ``opponent``: the group a snapshot played;
        ``turn``: the one group that learned from the batch, ``train.alternate_every``),
        evaluating and keeping a policy snapshot at the episodes where they are due. Returns
        whether an opponent-pool snapshot and a ``last.pt`` checkpoint are due."""
        t, counters = self.cfg.train, self.counters
        eval_every, every, total = int(t.eval_every), int(t.checkpoint_every), int(t.episodes)
        selector = next(iter(self.agents.values())).selector
        stats = batch_stats(batch, self.agents)
        pool_due = checkpoint_due = False
        for rec in self.tracker.update(batch):
            counters["episodes"] += 1
            ep = counters["episodes"]
            rec.update(stats)
            if self.population.size > 1:
                rec.update({f"{g}/lineage": k for g, k in self.population.current.items()})
            if turn is not None:
                rec["learning_group"] = turn
            rec.update(self.loss_log)
            rec.update(
                episode=ep,
                env_steps=counters["env_steps"],
                updates=counters["updates"],
                temperature=selector.temperature,
                epsilon=selector.epsilon,
                snapshot_opponent=opponent or "",
                wall_time=time.time() - self.start,
            )
            if eval_every and ep % eval_every == 0:
                rec.update(self.evaluate(ep))
            pool_due |= self.pool is not None and ep % int(t.pool_every) == 0
            self.last = rec
            self.history.write(rec)
            if self.logger is not None:
                for k, v in rec.items():
                    if isinstance(v, int | float):
                        self.logger.log_scalar(k, v, step=ep)
            bar.update(1)
            bar.set_postfix(_postfix(rec, self.base_env.group_names, self.eval_log), refresh=False)
            checkpoint_due |= bool(every) and ep % every == 0
            if int(t.snapshot_every) and ep % int(t.snapshot_every) == 0:
                self.checkpoint(snapshot_name(ep))  # small: networks only, for curves
            if ep >= total:
                break
        return pool_due, checkpoint_due

    def evaluate(self, episode: int) -> dict[str, float]:
        """Greedy rounds against the fixed opponents (``train.eval_*``); the best score so far
        saves ``best.pt``. Returns the ``eval/...`` entries for the episode's record."""
        t = self.cfg.train
        self.eval_log = evaluate_against_fixed(
            self.population.lineages[0],
            self.config_dict,
            self.run_dir,
            list(t.eval_opponents),
            int(t.eval_rounds),
            int(t.eval_num_envs),
            int(self.cfg.seed) + 7919,
        )
        if self.eval_log["eval/score"] > self.counters["best_score"]:
            self.counters.update(best_score=self.eval_log["eval/score"], best_episode=episode)
            self.checkpoint("best.pt")
        return self.eval_log

    def next_batch(self, pool_snapshot: bool) -> None:
        """Set the next batch up: snapshot the policies into the opponent pool (when due) and
        pick its opponent, then follow the exploration and learning-rate schedules."""
        if pool_snapshot:
            self.pool.snapshot()
        if self.pool is not None:
            self.pool.next_batch()
        self._draw_fixed()
        self._draw_lineages()
        self.set_progress()

    def _draw_lineages(self, draw: bool = True) -> None:
        """``train.population``: draw the lineage of each group that plays and learns the
        next batch (with ``draw=False``, keep the current one); ``self.agents`` and
        ``self.buffers`` follow it."""
        if draw:
            self.population.draw()
        self.agents = self.population.agents()
        self.buffers = self.population.current_buffers()

    def _draw_fixed(self) -> None:
        """``train.fixed_opponents`` mixtures: draw the member that plays the next batch."""
        for policy in self.fixed.values():
            if isinstance(policy, FixedMixture):
                policy.draw()

    def set_progress(self) -> None:
        """Anneal exploration over ``train.exploration_episodes`` and the learning rate over
        ``train.episodes`` to the episodes done."""
        t, episodes = self.cfg.train, self.counters["episodes"]
        every = self.population.all_agents()  # every lineage follows the run's schedule
        for a in every:
            a.set_progress(episodes / max(1, int(t.exploration_episodes)))
        set_learning_rate(every, self.cfg.algo, episodes / int(t.episodes))

    def checkpoint(self, name: str) -> None:
        """Save ``name``; ``last.pt`` also gets the run state (call at a batch boundary)."""
        pool, population = self.pool, self.population
        extra: dict[str, Any] = {"pool": pool.state_dict()} if pool is not None else {}
        if name == "last.pt" and population.size > 1:
            extra["lineages"] = [agents_state(m) for m in population.lineages[1:]]
            extra["population"] = population.state_dict()
        if name == "last.pt":
            loop = {"loss_log": self.loss_log, "eval_log": self.eval_log, "last": self.last}
            loop["wall_time"] = time.time() - self.start
            extra["run"] = capture_run_state(
                self.collector,
                self.base_env,
                self.population.named_buffers(),
                self.tracker,
                pool,
                self.acting,
                loop,
                self.cfg.train.checkpoint_buffer,
            )
        save_checkpoint(
            self.ckpt_dir / name,
            population.lineages[0],  # the run's result; the others: lineage<k>.pt at the end
            self.counters,
            self.config_dict,
            extra,
            keep_previous=name == "last.pt",
        )

    def finish(self) -> None:
        """The run ended: ``final.pt``, ``averaged.pt`` with ``train.average_last`` (when a
        snapshot exists: a run shorter than ``snapshot_every`` has none), ``best.pt`` when no
        evaluation wrote one, and drop ``last.prev.pt`` (half the disk)."""
        self.checkpoint("final.pt")
        for k, members in enumerate(self.population.lineages[1:], start=1):
            save_checkpoint(
                self.ckpt_dir / f"{lineage_name(k)}.pt", members, self.counters, self.config_dict
            )
        if int(self.cfg.train.average_last) and snapshot_files(self.ckpt_dir):
            average_snapshots(self.ckpt_dir, int(self.cfg.train.average_last))
        previous_path(self.ckpt_dir / "last.pt").unlink(missing_ok=True)
        if not (self.ckpt_dir / "best.pt").exists():
            self.checkpoint("best.pt")  # no evaluation ran: the final networks are the best we know
        experiment = getattr(self.logger, "experiment", None)  # wandb: close the run
        if hasattr(experiment, "finish"):
            experiment.finish()


def _postfix(
    rec: dict[str, Any], groups: tuple[str, ...], eval_log: dict[str, float]
) -> dict[str, str]:
    out = {}
    for g in groups:
        out[g[:4]] = f"r{rec[f'{g}/reward']:.0f} k{rec[f'{g}/kills']} s{rec[f'{g}/survivors']}"
    if f"{groups[0]}/loss" in rec:
        out["loss"] = f"{rec[f'{groups[0]}/loss']:.2e}"
    if f"{groups[0]}/entropy" in rec:
        out["ent"] = f"{rec[f'{groups[0]}/entropy']:.2f}"
    acc = [rec.get(f"{g}/attack_accuracy") for g in groups if f"{g}/attacks" in rec]
    if acc:
        out["acc"] = "/".join("-" if a is None else f"{a:.0%}" for a in acc)
    for key, val in eval_log.items():
        if key.endswith("/win_rate"):
            out[key.split("/")[1][:4]] = f"{val:.0%}"
    return out
