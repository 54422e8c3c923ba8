"""Load trained runs (or fixed opponents) as the sides of a face-off.

A *run directory* is what ``scripts/train.py`` writes: ``checkpoints/{final,last,best}.pt``
and ``episodes.jsonl``. Its checkpoint holds the full resolved config, from which the
agents are rebuilt. :func:`save_policy` writes ``checkpoints/policy.pt``, the networks a run
plays with and nothing else (one copy of the weights where ``final.pt`` has two, no
optimizer, RNG or replay state), small enough to publish beside a study's results; a run
directory holding only it loads as its ``final`` checkpoint. ``"random"``, ``"chaser"`` and
``"scripted"`` stand for the fixed opponents of
:mod:`gamfq_trl.evaluation.opponents`.

>>> side = load_run("random")          # doctest: +SKIP
>>> side = load_run("runs/battle/gamfq/seed0_...", which="final")  # doctest: +SKIP
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from .opponents import OPPONENTS, TASK_GROUPS, ChaserPolicy, RandomPolicy, ScriptedPolicy

__all__ = [
    "CHECKPOINT_NAMES",
    "FIXED_OPPONENTS",
    "LoadedRun",
    "RunError",
    "check_same_task",
    "eval_env_options",
    "find_run_dirs",
    "load_run",
    "read_run_checkpoint",
    "save_policy",
]

FIXED_OPPONENTS = OPPONENTS
"""Names accepted in place of a run path."""
CHECKPOINT_NAMES = ("final", "best", "last", "averaged", "policy")
"""Checkpoint files a run may hold (``checkpoints/<name>.pt``; ``policy``: :func:`save_policy`)."""
STRUCTURAL_FREE = (
    "seed",
    "num_envs",
    "max_steps",
    "radius",
    "view_grid",
    "slot_order",
    "action_order",
)
"""Env options two runs may differ in and still face each other (see :func:`eval_env_options`)."""


class RunError(ValueError):
    """A one-line error about a run path (bad directory, checkpoint or mismatch)."""


@dataclass
class LoadedRun:
    """One side of a face-off: a trained run, or a fixed opponent.

    Attributes:
        path: the run directory (``None`` for a fixed opponent).
        label: a short display name (``algo/seedN/dirname`` or the opponent's name).
        algo: algorithm name (``gamfq``, ``mfq``, ...) or ``random``/``chaser``/``scripted``.
        task: task name, ``None`` for a fixed opponent (it plays any task).
        config: the full resolved training config (``{}`` for a fixed opponent).
        agents: group -> ``GroupAgent`` with loaded networks (empty for a fixed opponent).
        which: which checkpoint was loaded (``final``/``best``/``last``), ``None`` if fixed.
        seed: the training seed, ``None`` if fixed.
        weights: the network weights it plays with (``online`` / ``target``, see
            ``train.eval_weights``), ``None`` if fixed.
    """

    path: Path | None
    label: str
    algo: str
    task: str | None
    config: dict[str, Any] = field(default_factory=dict)
    agents: dict[str, Any] = field(default_factory=dict)
    which: str | None = None
    seed: int | None = None
    weights: str | None = None

    @property
    def is_fixed(self) -> bool:
        """Whether this is a fixed opponent (random/chaser/scripted) rather than a trained run."""
        return self.path is None

    @property
    def env_options(self) -> dict[str, Any]:
        """The run's ``make_env`` options without ``task`` (``{}`` if fixed)."""
        env = dict(self.config.get("env", {}))
        env.pop("task", None)
        return env

    def group_policy(
        self, env: Any, group: str, generator: torch.Generator | None = None
    ) -> tuple[Any, list[Any]]:
        """The acting module of ``group`` for ``env`` and the primers it needs.

        A trained run returns its group network's policy (value network + selector; pass it
        through ``set_interaction_type("deterministic")`` for greedy play); a fixed opponent
        returns a fresh :class:`RandomPolicy` / :class:`ChaserPolicy` / :class:`ScriptedPolicy`
        built from ``env``.
        """
        if self.algo == "random":
            return RandomPolicy(group, int(env.n_actions[group]), generator), []
        if self.algo == "chaser":
            return ChaserPolicy.from_env(env, group, generator=generator), []
        if self.algo == "scripted":
            return ScriptedPolicy.from_env(env, group, generator=generator), []
        agent = self.agents[group]
        return agent.policy, list(agent.primers)


def _first_line(err: BaseException | str) -> str:
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__


def _resolve_checkpoint(path: Path, which: str) -> Path:
    if which not in CHECKPOINT_NAMES and not re.fullmatch(r"ep\d+|lineage\d+", which):
        raise RunError(
            f"which={which!r} is not allowed; expected one of {CHECKPOINT_NAMES}, a "
            "snapshot name epNNNNN (train.snapshot_every) or lineageK (train.population)"
        )
    if path.is_file() and path.suffix == ".pt":
        return path
    if not path.exists():
        raise RunError(
            f"{path}: no such run directory (expected a training run dir or one of "
            f"{', '.join(FIXED_OPPONENTS)})"
        )
    if not path.is_dir():
        raise RunError(f"{path}: not a directory (expected a training run dir with checkpoints/)")
    ckpt_dir = path / "checkpoints"
    found = sorted(p.stem for p in ckpt_dir.glob("*.pt")) if ckpt_dir.is_dir() else []
    if not found:
        raise RunError(
            f"{path}: no checkpoints (expected {ckpt_dir}/{which}.pt written by training)"
        )
    ckpt = ckpt_dir / f"{which}.pt"
    if which == "final" and not ckpt.is_file() and (ckpt_dir / "policy.pt").is_file():
        return ckpt_dir / "policy.pt"  # a published run: the final networks' playing weights
    if not ckpt.is_file():
        raise RunError(f"{path}: no checkpoints/{which}.pt (found: {', '.join(found)})")
    return ckpt


def read_run_checkpoint(path: str | Path, which: str = "final") -> tuple[Path, dict[str, Any]]:
    """The ``which`` checkpoint of run ``path`` (a run directory or a ``.pt`` file) and its
    state, with a one-line :class:`RunError` when it is missing, unreadable, or has no
    config with ``env`` and ``algo`` sections (what :func:`load_run` rebuilds from)."""
    from gamfq_trl.training.checkpoint import read_checkpoint

    ckpt = _resolve_checkpoint(Path(path), which)
    try:
        state = read_checkpoint(ckpt)
    except (ValueError, FileNotFoundError) as err:
        msg = _first_line(err).replace(f"{ckpt} ", "")
        raise RunError(f"{ckpt}: corrupted checkpoint ({msg})") from None
    config = state.get("config")
    if not isinstance(config, dict) or "env" not in config or "algo" not in config:
        raise RunError(f"{ckpt}: checkpoint has no 'config' with 'env' and 'algo' sections")
    return ckpt, state


def load_run(
    path: str | Path, which: str = "final", weights: str | None = None, task: str | None = None
) -> LoadedRun:
    """Load a run directory's ``checkpoints/<which>.pt`` and rebuild its agents.

    ``weights``: ``online`` or ``target`` (the soft-updated target network, see
    :mod:`gamfq_trl.training.weights`); ``None`` (default) follows the run's own
    ``train.eval_weights`` (``online`` for runs trained before that option).

    ``path`` may also be a ``.pt`` file, or ``"random"`` / ``"chaser"`` / ``"scripted"`` for a fixed
    opponent. Every failure raises :class:`RunError` with one line naming the path and what
    was expected: missing or non-directory path, no checkpoints, an unreadable or foreign
    checkpoint, a checkpoint without a config, or networks that do not fit the config.
    ``task``: require a run of that task (checked before the agents are rebuilt).
    """
    from gamfq_trl.algorithms import build_agent
    from gamfq_trl.envs import make_env
    from gamfq_trl.training.checkpoint import load_agents
    from gamfq_trl.training.weights import EVAL_WEIGHTS, load_target_weights

    if weights is not None and weights not in EVAL_WEIGHTS:
        raise RunError(f"weights={weights!r} is not allowed; expected one of {list(EVAL_WEIGHTS)}")
    if str(path) in FIXED_OPPONENTS:
        return LoadedRun(path=None, label=str(path), algo=str(path), task=None)
    path = Path(path)
    ckpt, state = read_run_checkpoint(path, which)
    run_dir = ckpt.parent.parent if ckpt.parent.name == "checkpoints" else ckpt.parent
    config = state["config"]
    env_cfg = dict(config["env"])
    algo_cfg = dict(config["algo"])
    required, task = task, env_cfg.get("task")
    algo = algo_cfg.pop("name", None)
    if task not in TASK_GROUPS or not algo:
        raise RunError(f"{ckpt}: config names task={task!r}, algo={algo!r}; not a known run")
    if required is not None and task != required:
        raise RunError(f"{path}: task {task!r}, not {required}")
    try:
        env = make_env(**{**env_cfg, "num_envs": 1, "seed": 0})
        agents = {g: build_agent(algo, env, g, algo_cfg) for g in env.group_names}
        load_agents(state, agents, optimizers=False)
    except Exception as err:  # a config or state dict that does not fit this code
        raise RunError(f"{ckpt}: cannot rebuild the agents ({_first_line(err)})") from None
    if weights is None:
        weights = str(dict(config.get("train") or {}).get("eval_weights", "online"))
    if weights == "target":
        try:
            load_target_weights(agents)
        except ValueError as err:
            raise RunError(f"{ckpt}: {err}") from None
    for agent in agents.values():
        agent.policy.eval()
    seed = config.get("seed")
    label = f"{algo}/seed{seed}/{run_dir.name}"
    return LoadedRun(
        path=run_dir,
        label=label,
        algo=str(algo),
        task=str(task),
        config=config,
        agents=agents,
        which=ckpt.stem,
        seed=None if seed is None else int(seed),
        weights=weights,
    )


def save_policy(run: LoadedRun, path: str | Path) -> Path:
    """Write the networks ``run`` plays with to ``path``, as a checkpoint for evaluation only.

    Each group's network holds the weights ``run`` plays with (``run.weights``: the online or
    the target copy) as both its online and its target copy, stored once (and once for all
    the groups that play the same network, as the battle teams do); the run's config
    goes with it, the optimizer, RNG, opponent pool and replay state do not. Loaded with
    :func:`load_run`, it plays exactly as ``run`` does (the same greedy actions, so the same
    face-offs); it cannot resume training. Written atomically; returns ``path``.

    >>> save_policy(load_run("runs/battle/gamfq/s0"), "gamfq_s0_policy.pt")  # doctest: +SKIP
    """
    from gamfq_trl.training.checkpoint import write_atomic

    if run.is_fixed:
        raise RunError(f"{run.label}: a fixed opponent has no networks to save")
    groups: dict[str, dict[str, Any]] = {}
    for group, agent in run.agents.items():
        state = agent.loss.state_dict()
        for key in list(state):
            online = key[len("target_") :]
            if key.startswith("target_") and online in state:
                state[key] = state[online]  # the same tensor: torch.save writes it once
        # groups that play one shared network (loaded as equal copies) share their tensors
        for other in groups.values():
            seen = other["loss"]
            if seen.keys() == state.keys() and all(
                seen[k].shape == v.shape and torch.equal(seen[k], v) for k, v in state.items()
            ):
                state = seen
                break
        groups[group] = {"loss": state, "optimizer": None}
    path = Path(path)
    source = {"weights": run.weights, "checkpoint": run.which, "label": run.label}
    write_atomic({"format": 1, "config": run.config, "groups": groups, "policy": source}, path)
    return path


def check_same_task(*sides: LoadedRun, task: str | None = None) -> str:
    """The common task of ``sides`` (fixed opponents adapt); ``task`` when all are fixed.

    Raises :class:`RunError` naming the runs when they were trained on different tasks, or
    when no task can be determined.
    """
    tasks = {s.task: s for s in sides if s.task is not None}
    if task is not None:
        for s in sides:
            if s.task is not None and s.task != task:
                raise RunError(f"{s.path}: trained on task {s.task!r}, but task={task!r} given")
        if task not in TASK_GROUPS:
            raise RunError(f"task={task!r} is not allowed; expected one of {list(TASK_GROUPS)}")
        return task
    if len(tasks) > 1:
        desc = ", ".join(f"{s.path} ({t})" for t, s in tasks.items())
        raise RunError(f"runs trained on different tasks: {desc}")
    if not tasks:
        raise RunError("both sides are fixed opponents: give the task (--task)")
    return next(iter(tasks))


def eval_env_options(sides: list[LoadedRun], task: str) -> dict[str, Any]:
    """``make_env`` options (without ``task``) under which ``sides`` can play each other.

    Trained runs must agree on the world (map size, agent counts, rewards, neighbourhood,
    ...); they may differ in :data:`STRUCTURAL_FREE` options: ``seed``/``num_envs`` are set
    by the face-off, ``max_steps`` is taken from the first run, ``view_grid`` is on if any
    run needs it, ``action_order`` is ``"random"`` if any run trained with it (a symmetric
    referee; MAgent2's group order moves red first), and ``radius`` and ``slot_order`` differences are handled per group by the
    face-off (:func:`gamfq_trl.evaluation.faceoff.apply_group_radius`,
    :func:`gamfq_trl.evaluation.faceoff.apply_group_slot_order`).
    """
    runs = [s for s in sides if not s.is_fixed]
    if not runs:
        return {}

    def world(side: LoadedRun) -> dict[str, Any]:
        # compare resolved task options, so that defaults spelled out equal defaults left out
        from gamfq_trl.envs import make_task

        opts = {k: v for k, v in side.env_options.items() if k not in STRUCTURAL_FREE}
        try:
            full = make_task(task, **opts).to_dict()
        except (ValueError, TypeError) as err:
            raise RunError(f"{side.path}: its env options do not build ({err})") from None
        return {k: v for k, v in full.items() if k not in STRUCTURAL_FREE and k != "task"}

    base = world(runs[0])
    for other in runs[1:]:
        opts = world(other)
        if opts != base:
            diff = sorted(k for k in set(opts) | set(base) if opts.get(k) != base.get(k))
            raise RunError(
                f"{runs[0].path} and {other.path}: trained on different {task} worlds "
                f"(options {', '.join(diff)} differ)"
            )
    out = {k: v for k, v in runs[0].env_options.items() if k not in STRUCTURAL_FREE}
    if "max_steps" in runs[0].env_options:
        out["max_steps"] = runs[0].env_options["max_steps"]
    if any(s.env_options.get("view_grid") for s in runs):
        out["view_grid"] = True
    if any(s.env_options.get("action_order") == "random" for s in runs):
        out["action_order"] = "random"
    return out


def find_run_dirs(root: str | Path) -> list[Path]:
    """Every directory under ``root`` (itself included) holding ``checkpoints/*.pt``, sorted."""
    root = Path(root)
    dirs = {p.parent.parent for p in root.rglob("checkpoints/*.pt")}
    return sorted(dirs)
