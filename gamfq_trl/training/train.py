"""Self-play training, top to bottom: env -> agents -> collector -> replay -> losses.

Both groups run the same algorithm with their own networks, optimizers and target networks,
and both learn. One collector drives one policy that is the sequence of the groups' policies.
"""

from __future__ import annotations

import math
import random
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, TransformedEnv
from tqdm.auto import tqdm

from gamfq_trl.algorithms import GroupAgent, build_agent, get_algorithm, make_config
from gamfq_trl.envs import make_env, make_task
from gamfq_trl.training.checkpoint import (
    CHECKPOINT_DIR,
    load_agents,
    previous_path,
    read_last_checkpoint,
    restore_rng,
    save_checkpoint,
)
from gamfq_trl.training.episode_stats import EpisodeLog, EpisodeTracker
from gamfq_trl.training.evaluate import FIXED_OPPONENTS, evaluate_against_fixed
from gamfq_trl.training.logging import make_logger
from gamfq_trl.training.nstep import n_step_transitions
from gamfq_trl.training.opponent_pool import OpponentPool, SwitchablePolicy
from gamfq_trl.training.run_state import (
    StopSignals,
    TrainingInterrupted,
    capture_run_state,
    restore_run_state,
    trim_logs,
)
from gamfq_trl.training.sharing import SYMMETRIC_TASKS, share_network, swap_groups
from gamfq_trl.training.team_reward import mix_team_reward
from gamfq_trl.training.weights import EVAL_WEIGHTS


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
    for name in ("eval_every", "opponent_pool", "snapshot_every"):
        if int(t[name]) < 0:
            raise ValueError(f"train.{name}={t[name]} must be >= 0 (0 disables)")
    if int(t.eval_every) and (int(t.eval_rounds) < 2 or int(t.eval_num_envs) < 1):
        raise ValueError(
            f"train.eval_rounds={t.eval_rounds} must be >= 2 (both sides) and "
            f"train.eval_num_envs={t.eval_num_envs} >= 1"
        )
    if int(t.opponent_pool) and int(t.pool_every) < 1:
        raise ValueError(f"train.pool_every={t.pool_every} must be >= 1")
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
    get_algorithm(cfg.algo.name)
    make_config(cfg.algo.name, algo_options(cfg))
    make_task(**env_options(cfg))  # the env options (NaN rewards, agents that do not fit)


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


def set_learning_rate(agents: dict[str, GroupAgent], algo: Any, fraction: float) -> None:
    """``algo.lr_end``: the learning rate ``fraction`` of the way from ``lr`` to ``lr_end``."""
    lr_end = algo.get("lr_end", None)
    if lr_end is None:
        return
    lr = float(algo.lr) + min(max(fraction, 0.0), 1.0) * (float(lr_end) - float(algo.lr))
    for agent in agents.values():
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
    buffer holds ``warmup_steps``. On-policy agents (MFAC): one pass over the fresh batch."""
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
        whole = batch.reshape(-1)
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
    validate_config(cfg)
    run_dir = Path(run_dir)
    resume_state = None
    if cfg.train.resume:
        run_dir = Path(cfg.train.resume)
        resume_state, used = read_last_checkpoint(run_dir / CHECKPOINT_DIR)
        if used.name != "last.pt":  # an unreadable last.pt must not become last.prev.pt
            (run_dir / CHECKPOINT_DIR / "last.pt").unlink(missing_ok=True)
        saved = resume_state["config"]
        for key in ("env", "algo"):
            if saved[key] != OmegaConf.to_container(cfg[key], resolve=True):
                raise ValueError(
                    f"train.resume={run_dir}: its {key} config differs from this run's; "
                    f"resume with the same {key} options"
                )
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt_dir = run_dir / CHECKPOINT_DIR
    device = torch.device(cfg.device)
    config_dict = OmegaConf.to_container(cfg, resolve=True)
    t = cfg.train
    if t.threads:
        torch.set_num_threads(int(t.threads))

    # --- env, agents, one policy acting for every group
    seed_everything(int(cfg.seed))
    base_env = make_env(**env_options(cfg))
    agents = build_agents(base_env, cfg, device)
    if use_shared_network(cfg):
        agents = share_network(agents, base_env)
    primers = [p for a in agents.values() for p in a.primers]
    # clones: the env expands its primers' specs to its batch, the agents keep pristine ones
    env = TransformedEnv(base_env, Compose(*[p.clone() for p in primers])) if primers else base_env
    acting = {g: SwitchablePolicy(a.policy) for g, a in agents.items()}
    policy = TensorDictSequential(*acting.values())
    pool = None
    if int(t.opponent_pool) > 0:
        pool = OpponentPool(
            acting, int(t.opponent_pool), float(t.pool_probability), random.Random(cfg.seed)
        )

    counters: dict[str, Any] = {"episodes": 0, "env_steps": 0, "updates": 0}
    counters.update(best_score=-math.inf, best_episode=0)
    if resume_state is not None:
        load_agents(resume_state, agents)
        counters.update(resume_state["counters"])
        if pool is not None and "pool" in resume_state:
            pool.load_state_dict(resume_state["pool"])

    def checkpoint(name: str) -> None:
        """Save ``name``; ``last.pt`` also gets the run state (call at a batch boundary)."""
        extra: dict[str, Any] = {"pool": pool.state_dict()} if pool is not None else {}
        if name == "last.pt":
            loop = {"loss_log": loss_log, "eval_log": eval_log, "last": last}
            loop["wall_time"] = time.time() - start
            extra["run"] = capture_run_state(
                collector, base_env, buffers, tracker, pool, acting, loop, t.checkpoint_buffer
            )
        save_checkpoint(
            ckpt_dir / name, agents, counters, config_dict, extra, keep_previous=name == "last.pt"
        )

    # --- one replay buffer per off-policy group: an entry is one world step of that group,
    # only the keys its loss reads (so a group can sit out batches it played as a snapshot)
    buffers = {
        g: TensorDictReplayBuffer(
            storage=LazyTensorStorage(int(t.buffer_size), device=device),
            batch_size=int(t.batch_size),
        )
        for g, a in agents.items()
        if not a.on_policy and a.shared_with is None
    }
    num_envs = base_env.num_envs
    collector = Collector(
        env,
        policy,
        frames_per_batch=int(t.steps_per_batch) * num_envs,
        total_frames=-1,
        env_device="cpu",
        policy_device=device,
        storing_device=device,
        auto_register_policy_transforms=False,
    )
    if resume_state is not None:
        trim_logs(run_dir, int(counters["episodes"]))  # each episode is logged once
    logger = make_logger(cfg, run_dir)
    history = EpisodeLog(run_dir / "episodes.jsonl")
    tracker = EpisodeTracker.from_env(base_env)
    total, explore = int(t.episodes), max(1, int(t.exploration_episodes))
    eval_every, every = int(t.eval_every), int(t.checkpoint_every)
    last: dict[str, Any] = {}
    loss_log: dict[str, float] = {}
    eval_log: dict[str, float] = {}
    start = time.time()
    if resume_state is not None and "run" in resume_state:
        loop = restore_run_state(
            resume_state["run"], collector, base_env, buffers, tracker, pool, acting
        )
        loss_log, eval_log, last = loop["loss_log"], loop["eval_log"], loop["last"]
        start -= loop["wall_time"]
    elif resume_state is not None:  # an older checkpoint without run state: not exact
        base_env.set_seed(int(cfg.seed) + 1000 * int(counters["episodes"]))
        collector.reset()
    if resume_state is not None:
        restore_rng(resume_state)  # last: building the collector and logger drew from them
    bar = tqdm(total=total, initial=counters["episodes"], desc="episodes", dynamic_ncols=True)
    for a in agents.values():
        a.set_progress(counters["episodes"] / explore)
    set_learning_rate(agents, cfg.algo, counters["episodes"] / total)
    stop = StopSignals().install()  # SIGTERM / SIGINT: checkpoint at the batch end, then stop
    try:
        for batch in collector:
            if counters["episodes"] >= total:
                break
            counters["env_steps"] += batch.numel()
            snapshot_group = pool.opponent if pool is not None else None
            learners = [g for g in agents if g != snapshot_group]
            signal = mix_team_reward(batch, list(agents), float(t.team_reward))
            replay = signal
            if int(t.n_step) > 1 and buffers:
                replay = n_step_transitions(
                    signal, list(agents), int(t.n_step), float(cfg.algo.gamma)
                )
            for g in learners:
                owner = agents[g].shared_with or g
                if owner in buffers:
                    steps = replay if owner == g else swap_groups(replay, owner, g)
                    keys = agents[owner].loss.in_keys
                    buffers[owner].extend(steps.reshape(-1).select(*keys, strict=False))
            loss_log = learn(agents, signal, buffers, cfg, counters, learners) or loss_log
            stats = batch_stats(batch, agents)
            due_eval = due_pool = due_checkpoint = False
            for rec in tracker.update(batch):
                counters["episodes"] += 1
                ep = counters["episodes"]
                rec.update(stats)
                rec.update(loss_log)
                rec.update(
                    episode=ep,
                    env_steps=counters["env_steps"],
                    updates=counters["updates"],
                    temperature=next(iter(agents.values())).selector.temperature,
                    epsilon=next(iter(agents.values())).selector.epsilon,
                    snapshot_opponent=snapshot_group or "",
                    wall_time=time.time() - start,
                )
                due_eval |= bool(eval_every) and ep % eval_every == 0
                due_pool |= pool is not None and ep % int(t.pool_every) == 0
                if due_eval:
                    eval_log = evaluate_against_fixed(
                        agents,
                        config_dict,
                        run_dir,
                        list(t.eval_opponents),
                        int(t.eval_rounds),
                        int(t.eval_num_envs),
                        int(cfg.seed) + 7919,
                    )
                    rec.update(eval_log)
                    if eval_log["eval/score"] > counters["best_score"]:
                        counters.update(best_score=eval_log["eval/score"], best_episode=ep)
                        checkpoint("best.pt")
                    due_eval = False
                last = rec
                history.write(rec)
                if logger is not None:
                    for k, v in rec.items():
                        if isinstance(v, int | float):
                            logger.log_scalar(k, v, step=ep)
                bar.update(1)
                bar.set_postfix(_postfix(rec, base_env.group_names, eval_log), refresh=False)
                due_checkpoint |= bool(every) and ep % every == 0
                if int(t.snapshot_every) and ep % int(t.snapshot_every) == 0:
                    checkpoint(snapshot_name(ep))  # small: networks only, for curves
                if ep >= total:
                    break
            if due_pool:
                pool.snapshot()
            if pool is not None:
                pool.next_batch()
            for a in agents.values():
                a.set_progress(counters["episodes"] / explore)
            set_learning_rate(agents, cfg.algo, counters["episodes"] / total)
            done = counters["episodes"] >= total
            if due_checkpoint or done or stop.signum is not None:
                checkpoint("last.pt")  # a batch boundary: the resumed run continues from here
            if stop.signum is not None:
                raise TrainingInterrupted(
                    f"stopped by {stop.name} after episode {counters['episodes']}: checkpoint "
                    f"saved to {ckpt_dir / 'last.pt'}; continue with train.resume={run_dir}",
                    stop.signum,
                )
            if done:
                break
    finally:
        stop.restore()
        bar.close()
        history.close()
        collector.shutdown()
    checkpoint("final.pt")
    previous_path(ckpt_dir / "last.pt").unlink(missing_ok=True)  # the run ended: halve the disk
    if not (ckpt_dir / "best.pt").exists():
        checkpoint("best.pt")  # no evaluation ran: the final networks are the best we know
    if (
        logger is not None
        and hasattr(logger, "experiment")
        and hasattr(logger.experiment, "finish")
    ):
        logger.experiment.finish()
    return last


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
