"""One team from the groups of several runs (``scripts/compose_team.py``).

A run trained with ``train.fixed_opponents`` learns one group only: predator-prey prey
trained against the finished predator lineages of a self-play run (docs/learning.md,
"Against the finished lineages of their own run") sit in one run directory, predators
trained the same way in another. :func:`compose_team` writes a run directory whose
``checkpoints/final.pt`` holds each group's networks from the run named for it, so that
face-offs, ``pp_compare.py`` and round-robins play the composed team as any run::

    python scripts/compose_team.py runs/pp/team_s0 predator=runs/pp/predresp_s0 prey=runs/pp/preyresp_s0

The runs must be of the same task, algorithm and network configuration (the ``algo`` and
``env`` sections of their configs equal, ``env.seed`` aside) and play the same weights
(``train.eval_weights``); every group of the task is named once. The composed config is the
first source's, without ``train.fixed_opponents``; the checkpoint records its sources under
``composed_from``. Optimizer states are dropped: the composed run is for playing, not for
resuming.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from gamfq_trl.training.checkpoint import write_atomic

from .opponents import TASK_GROUPS
from .runs import RunError, read_run_checkpoint

__all__ = ["compose_team", "parse_group_sources"]


def parse_group_sources(items: list[str]) -> dict[str, str]:
    """``["predator=runs/a", "prey=runs/b"]`` -> ``{"predator": "runs/a", "prey": "runs/b"}``;
    one-line :class:`RunError` for an item without ``=`` or a group named twice."""
    sources: dict[str, str] = {}
    for item in items:
        group, sep, path = item.partition("=")
        if not sep or not group or not path:
            raise RunError(f"{item!r} is not GROUP=RUN (e.g. prey=runs/pp/s0)")
        if group in sources:
            raise RunError(f"group {group!r} is named twice ({sources[group]!r} and {path!r})")
        sources[group] = path
    return sources


def _differences(a: Mapping[str, Any], b: Mapping[str, Any], skip: tuple[str, ...] = ()) -> list:
    keys = (set(a) | set(b)) - set(skip)
    return sorted(k for k in keys if a.get(k) != b.get(k))


def compose_team(
    sources: Mapping[str, str | Path], out_dir: str | Path, which: str = "final"
) -> Path:
    """Write ``out_dir/checkpoints/final.pt`` with group ``g``'s networks taken from the
    ``which`` checkpoint of ``sources[g]`` (a run directory or a ``.pt`` file); returns its
    path. Raises a one-line :class:`RunError` before writing anything when the sources do
    not fit together (see the module docstring)."""
    if not sources:
        raise RunError("no groups given (expected GROUP=RUN for every group of the task)")
    states, ckpts = {}, {}
    for group, path in sources.items():
        ckpts[group], states[group] = read_run_checkpoint(path, which)
    first = next(iter(sources))
    config = states[first]["config"]
    task = config["env"].get("task")
    if task not in TASK_GROUPS:
        raise RunError(f"{ckpts[first]}: config names task={task!r}; not a known run")
    groups = list(TASK_GROUPS[task])
    unknown = sorted(set(sources) - set(groups))
    missing = [g for g in groups if g not in sources]
    if unknown or missing:
        raise RunError(
            f"task {task!r} has groups {groups}: name each once as GROUP=RUN "
            f"(unknown: {unknown}, missing: {missing})"
        )
    weights = dict(config.get("train") or {}).get("eval_weights", "online")
    for group, state in states.items():
        other = state["config"]
        if other["env"].get("task") != task:
            raise RunError(
                f"{ckpts[group]} is a {other['env'].get('task')!r} run, {ckpts[first]} a "
                f"{task!r} one: compose runs of one task"
            )
        if group not in state["groups"]:
            raise RunError(f"{ckpts[group]}: has no group {group!r} ({sorted(state['groups'])})")
        for section, skip in (("env", ("seed",)), ("algo", ())):
            diff = _differences(config[section], other[section], skip)
            if diff:
                raise RunError(
                    f"{ckpts[group]} and {ckpts[first]} differ in {section}.{diff[0]} "
                    f"({other[section].get(diff[0])!r} vs {config[section].get(diff[0])!r}): "
                    "their networks do not make one team"
                )
        own = dict(other.get("train") or {}).get("eval_weights", "online")
        if own != weights:
            raise RunError(
                f"{ckpts[group]} plays its {own} weights, {ckpts[first]} its {weights} ones "
                "(train.eval_weights): compose runs that play the same weights"
            )
    composed = copy.deepcopy(config)
    composed.get("train", {}).pop("fixed_opponents", None)
    state = {
        "format": 1,
        "config": composed,
        "counters": {},
        "groups": {g: {"loss": states[g]["groups"][g]["loss"], "optimizer": None} for g in groups},
        "composed_from": {g: str(ckpts[g]) for g in groups},
    }
    out = Path(out_dir) / "checkpoints" / "final.pt"
    write_atomic(state, out)
    return out
