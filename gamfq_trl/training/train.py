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
from gamfq_trl.envs import make_env
from gamfq_trl.training.checkpoint import (
    CHECKPOINT_DIR,
    load_agents,
    read_checkpoint,
    restore_rng,
    save_checkpoint,
)
from gamfq_trl.training.episode_stats import EpisodeLog, EpisodeTracker
from gamfq_trl.training.logging import make_logger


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
    get_algorithm(cfg.algo.name)
    make_config(cfg.algo.name, algo_options(cfg))


def algo_options(cfg: DictConfig) -> dict[str, Any]:
    """The algo group's options without its ``name``."""
    opts = OmegaConf.to_container(cfg.algo, resolve=True)
    opts.pop("name")
    return opts


def env_options(cfg: DictConfig) -> dict[str, Any]:
    """The env group's options as ``make_env`` keyword arguments."""
    opts = OmegaConf.to_container(cfg.env, resolve=True)
    opts.setdefault("seed", cfg.seed)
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


def update(agents: dict[str, GroupAgent], sample, counters: dict[str, Any]) -> dict[str, float]:
    """One gradient step per group on the same sampled env steps; soft target update.

    The loss to minimise is the sum of the loss module's ``loss*`` entries."""
    out: dict[str, float] = {}
    for g, agent in agents.items():
        losses = agent.loss(sample)
        loss = sum(v for k, v in losses.items() if k.startswith("loss"))
        if not torch.isfinite(loss):
            raise FloatingPointError(
                f"loss of group {g!r} is {loss.item()} at update {counters['updates']} "
                f"(episode {counters['episodes']}); stopping, the last good checkpoint is kept"
            )
        agent.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(agent.loss.parameters(), agent.grad_clip)
        agent.optimizer.step()
        if agent.target_updater is not None:
            agent.target_updater.step()
        out[f"{g}/loss"] = float(loss.detach())
        for k, v in losses.items():
            if k != "loss":
                out[f"{g}/{k}"] = float(v.detach())
    counters["updates"] += 1
    return out


def learn(
    agents: dict[str, GroupAgent], batch, buffer, cfg: DictConfig, counters: dict[str, Any]
) -> dict[str, float]:
    """All updates after one collected batch, averaged for logging.

    Off-policy agents: ``replay_ratio * new steps / batch_size`` replay mini-batches once the
    buffer holds ``warmup_steps``. On-policy agents (MFAC): one pass over the fresh batch."""
    off = {g: a for g, a in agents.items() if not a.on_policy}
    on = {g: a for g, a in agents.items() if a.on_policy}
    results: list[dict[str, float]] = []
    if off and len(buffer) >= int(cfg.train.warmup_steps):
        n = math.ceil(float(cfg.train.replay_ratio) * batch.numel() / buffer.batch_size)
        results += [update(off, buffer.sample(), counters) for _ in range(n)]
    if on:
        flat = batch.reshape(-1)
        order = torch.randperm(flat.numel(), device=flat.device)
        for idx in order.split(int(cfg.train.batch_size)):
            results.append(update(on, flat[idx], counters))
    sums: dict[str, float] = {}
    for res in results:
        for k, v in res.items():
            sums[k] = sums.get(k, 0.0) + v / len(results)
    return sums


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
        resume_state = read_checkpoint(run_dir / CHECKPOINT_DIR / "last.pt")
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
    torch.set_num_threads(int(cfg.train.threads)) if cfg.train.threads else None

    seed_everything(int(cfg.seed))
    base_env = make_env(**env_options(cfg))
    agents = build_agents(base_env, cfg, device)
    primers = [p for a in agents.values() for p in a.primers]
    env = TransformedEnv(base_env, Compose(*primers)) if primers else base_env
    policy = TensorDictSequential(*[a.policy for a in agents.values()])

    counters: dict[str, Any] = {"episodes": 0, "env_steps": 0, "updates": 0}
    if resume_state is not None:
        load_agents(resume_state, agents)
        counters.update(resume_state["counters"])
        restore_rng(resume_state)
        env.set_seed(int(cfg.seed) + 1000 * int(counters["episodes"]))

    # the buffer keeps one entry per world step (all agents of all groups), only the keys the
    # losses read
    keys = sorted({k for a in agents.values() for k in a.loss.in_keys}, key=str)
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(int(cfg.train.buffer_size), device=device),
        batch_size=int(cfg.train.batch_size),
    )
    num_envs = base_env.num_envs
    collector = Collector(
        env,
        policy,
        frames_per_batch=int(cfg.train.steps_per_batch) * num_envs,
        total_frames=-1,
        env_device="cpu",
        policy_device=device,
        storing_device=device,
        auto_register_policy_transforms=False,
    )
    logger = make_logger(cfg, run_dir)
    history = EpisodeLog(run_dir / "episodes.jsonl")
    tracker = EpisodeTracker(base_env.group_names, base_env.n_agents, num_envs)
    total = int(cfg.train.episodes)
    explore = max(1, int(cfg.train.exploration_episodes))
    every = int(cfg.train.checkpoint_every)
    last: dict[str, Any] = {}
    loss_log: dict[str, float] = {}
    start = time.time()
    bar = tqdm(total=total, initial=counters["episodes"], desc="episodes", dynamic_ncols=True)
    for a in agents.values():
        a.set_progress(counters["episodes"] / explore)
    try:
        for batch in collector:
            if counters["episodes"] >= total:
                break
            counters["env_steps"] += batch.numel()
            if any(not a.on_policy for a in agents.values()):
                buffer.extend(batch.reshape(-1).select(*keys, strict=False))
            loss_log = learn(agents, batch, buffer, cfg, counters) or loss_log
            stats = batch_stats(batch, agents)
            for rec in tracker.update(batch):
                counters["episodes"] += 1
                rec.update(stats)
                rec.update(loss_log)
                rec.update(
                    episode=counters["episodes"],
                    env_steps=counters["env_steps"],
                    updates=counters["updates"],
                    temperature=next(iter(agents.values())).selector.temperature,
                    wall_time=time.time() - start,
                )
                last = rec
                history.write(rec)
                if logger is not None:
                    for k, v in rec.items():
                        logger.log_scalar(k, v, step=counters["episodes"])
                bar.update(1)
                bar.set_postfix(_postfix(rec, base_env.group_names), refresh=False)
                if every and counters["episodes"] % every == 0:
                    save_checkpoint(ckpt_dir / "last.pt", agents, counters, config_dict)
                if counters["episodes"] >= total:
                    break
            for a in agents.values():
                a.set_progress(counters["episodes"] / explore)
    finally:
        bar.close()
        history.close()
        collector.shutdown()
    save_checkpoint(ckpt_dir / "last.pt", agents, counters, config_dict)
    save_checkpoint(ckpt_dir / "final.pt", agents, counters, config_dict)
    if (
        logger is not None
        and hasattr(logger, "experiment")
        and hasattr(logger.experiment, "finish")
    ):
        logger.experiment.finish()
    return last


def _postfix(rec: dict[str, Any], groups: tuple[str, ...]) -> dict[str, str]:
    out = {}
    for g in groups:
        out[g[:4]] = f"r{rec[f'{g}/reward']:.0f} k{rec[f'{g}/kills']} s{rec[f'{g}/survivors']}"
    if f"{groups[0]}/loss" in rec:
        out["loss"] = f"{rec[f'{groups[0]}/loss']:.3f}"
    if f"{groups[0]}/entropy" in rec:
        out["ent"] = f"{rec[f'{groups[0]}/entropy']:.2f}"
    return out
