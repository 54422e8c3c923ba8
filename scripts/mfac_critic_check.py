"""Offline check behind docs/reproduction.md "MFAC": can MFAC's critic learn which attacks
hit from uniform-play battle data, when trained alone, with the full loss through a shared
trunk, and with the actor detached from the trunk (``algo.actor_detach_state=true``)?

    python scripts/mfac_critic_check.py [--batches 10] [--epochs 3] [--seed 0]

Collects ``--batches`` rollouts of 4 battle worlds x 100 steps with uniform-random teams,
trains a fresh red MFAC agent on them (``--epochs`` passes of 32-step mini-batches, Adam at
the config's learning rate) and prints the hit-minus-miss gap of its critic's Q values on a
held-out rollout (:func:`gamfq_trl.evaluation.attacks.attack_value_gap`), before and after.
Extra ``key=value`` arguments are Hydra overrides of the MFAC config (``algo.n_step=16``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

VARIANTS = {
    "critic loss alone": ({}, ("loss_critic",)),
    "full loss, shared trunk": ({}, None),
    "full loss, actor detached": ({"actor_detach_state": True}, None),
}


def hit_miss_gap(agent, td, spec) -> float:
    """``hit - miss`` of ``agent``'s critic on ``td``'s in-reach agent-steps."""
    import torch

    from gamfq_trl.evaluation.attacks import attack_value_gap

    with torch.no_grad():
        out = agent.value_network(td.clone())
    gap = attack_value_gap(out, spec)
    return gap["hit"] - gap["miss"]


def run_check(
    batches: int = 10, epochs: int = 3, seed: int = 0, overrides: list[str] | None = None
) -> dict[str, tuple[float, float]]:
    """``{variant: (gap before, gap after)}`` for :data:`VARIANTS`."""
    import torch
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf
    from tensordict.nn import TensorDictSequential

    from gamfq_trl.algorithms import build_agent
    from gamfq_trl.envs import make_env
    from gamfq_trl.evaluation.attacks import attack_specs
    from gamfq_trl.evaluation.opponents import RandomPolicy
    from gamfq_trl.training.config import register_configs

    torch.set_num_threads(1)
    register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        cfg = compose("config", overrides=["algo=mfac", "env=battle", *(overrides or [])])
    env_cfg = OmegaConf.to_container(cfg.env, resolve=True)
    algo_cfg = OmegaConf.to_container(cfg.algo, resolve=True)
    algo_cfg.pop("name")
    env = make_env(**{**env_cfg, "num_envs": 4, "seed": seed})
    gens = [torch.Generator().manual_seed(seed * 10 + i) for i in range(2)]
    teams = TensorDictSequential(
        *[RandomPolicy(g, int(env.n_actions[g]), gens[i]) for i, g in enumerate(env.group_names)]
    )
    with torch.no_grad():
        data = [env.rollout(100, teams, break_when_any_done=False) for _ in range(batches)]
        test = env.rollout(100, teams, break_when_any_done=False)
    spec = attack_specs(env)["red"]
    out = {}
    for name, (extra, terms) in VARIANTS.items():
        torch.manual_seed(seed)
        agent = build_agent("mfac", env, "red", {**algo_cfg, **extra})
        before = hit_miss_gap(agent, test, spec)
        gen = torch.Generator().manual_seed(seed)
        for _ in range(epochs):
            for td in data:
                flat = td.reshape(-1)
                for idx in torch.randperm(flat.numel(), generator=gen).split(32):
                    losses = agent.loss(flat[idx])
                    keys = terms or [k for k in losses.keys() if k.startswith("loss")]  # noqa: SIM118
                    loss = sum(losses[k] for k in keys)
                    agent.optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(agent.loss.parameters(), agent.grad_clip)
                    agent.optimizer.step()
                    agent.target_updater.step()
        out[name] = (before, hit_miss_gap(agent, test, spec))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", type=int, default=10, help="training rollouts (default 10)")
    p.add_argument("--epochs", type=int, default=3, help="passes over them (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("overrides", nargs="*", help="Hydra overrides of the MFAC config")
    args = p.parse_args(argv)
    if args.batches < 1 or args.epochs < 1:
        print("error: --batches and --epochs must be >= 1", file=sys.stderr)
        return 2
    for name, (before, after) in run_check(
        args.batches, args.epochs, args.seed, args.overrides
    ).items():
        print(f"{name:28s} hit-minus-miss Q gap {before:+.4f} -> {after:+.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
