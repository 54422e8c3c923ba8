"""Algorithms, one small file each, looked up by the ``algo=`` name.

Each module defines ``CONFIG`` (a dataclass of its hyper-parameters) and
``build(env, group, cfg) -> GroupAgent``.
"""

from __future__ import annotations

from dataclasses import fields
from types import ModuleType
from typing import Any

from gamfq_trl.algorithms import gamfq, gamfq_random_gate, iql, mfac, mfq, pomfq
from gamfq_trl.algorithms.base import GroupAgent, QAlgorithmConfig

ALGORITHMS: dict[str, ModuleType] = {
    "gamfq": gamfq,
    "mfq": mfq,
    "mfac": mfac,
    "pomfq": pomfq,
    "iql": iql,
    "gamfq_random_gate": gamfq_random_gate,
}


def get_algorithm(name: str) -> ModuleType:
    """The algorithm module for ``name``; unknown names list the valid ones."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algo {name!r}; valid: {', '.join(sorted(ALGORITHMS))}")
    return ALGORITHMS[name]


def make_config(name: str, options: dict[str, Any]) -> Any:
    """Instantiate ``name``'s config dataclass, rejecting unknown options by name."""
    cls = get_algorithm(name).CONFIG
    allowed = {f.name for f in fields(cls)}
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise ValueError(
            f"unknown option(s) {unknown} for algo {name!r}; allowed: {', '.join(sorted(allowed))}"
        )
    return cls(**options)


def build_agent(name: str, env: Any, group: str, options: dict[str, Any]) -> GroupAgent:
    """Build ``group``'s agent for algorithm ``name`` with config ``options``."""
    return get_algorithm(name).build(env, group, make_config(name, options))


__all__ = [
    "ALGORITHMS",
    "GroupAgent",
    "QAlgorithmConfig",
    "build_agent",
    "get_algorithm",
    "make_config",
]
