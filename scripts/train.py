"""Train mean-field MARL by self-play: `python scripts/train.py algo=gamfq env=predator_prey`.

Any option is a Hydra override (`env.radius=4 train.episodes=200 seed=1`); sweeps with `-m`
(`-m env.radius=2,4,6,8`, add `hydra/launcher=joblib` to run them in parallel).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from gamfq_trl.training.config import register_configs

os.environ.setdefault("WANDB_MODE", "offline")
register_configs()
CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


def _one_line(err: BaseException) -> str:
    """A composition error as one line: an unknown config group option lists the valid ones;
    a type error names the option (``algo.lr: Value 'abc' ... could not be converted ...``)."""
    from hydra.errors import MissingConfigException

    chain = [err]
    while chain[-1].__cause__ is not None:
        chain.append(chain[-1].__cause__)
    for e in chain:
        if isinstance(e, MissingConfigException) and e.options is not None and e.missing_cfg_file:
            group, _, name = str(e.missing_cfg_file).rpartition("/")
            valid = sorted(o for o in e.options if not o.startswith("base_"))  # schemas
            return f"unknown {group} {name!r}; valid: {', '.join(valid)}"
        key = getattr(e, "full_key", None)
        if key:
            return f"{key}: {str(e).splitlines()[0]}"
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    return "; ".join(lines)


def compose_config(argv: list[str]) -> DictConfig | str:
    """The config a single run of these command-line overrides trains with (``hydra.*``
    overrides are left out), or the one-line composition error."""
    overrides = [a for a in argv if not a.lstrip("+~").startswith(("hydra.", "hydra/"))]
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return compose("config", overrides=overrides)
    except (HydraException, OmegaConfBaseException) as err:
        return _one_line(err)


def precheck(argv: list[str]) -> str | None:
    """Compose the config from the command line's overrides as Hydra will (single runs only;
    flags are left to Hydra) and return the one-line error, if any, so that a bad override
    (``algo=nosuch``, ``algo.lr=abc``) fails before Hydra starts."""
    if any(a.startswith("-") for a in argv):  # -m sweeps, --cfg, --help: Hydra's own paths
        return None
    cfg = compose_config(argv)
    return cfg if isinstance(cfg, str) else None


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> None:
    from gamfq_trl.training import train
    from gamfq_trl.training.run_state import TrainingInterrupted

    try:
        train(cfg, HydraConfig.get().runtime.output_dir)
    except TrainingInterrupted as stop:  # SIGTERM / SIGINT: a checkpoint was saved
        print(stop, file=sys.stderr)
        sys.exit(128 + stop.signum)
    except KeyboardInterrupt:  # a second signal: no new checkpoint
        print("interrupted: stopped at once, the last good checkpoint is kept", file=sys.stderr)
        sys.exit(130)
    except (ValueError, OSError, FloatingPointError) as err:  # OSError: FileNotFoundError...
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    problem = precheck(sys.argv[1:])
    if problem is not None:
        print(f"error: {problem}", file=sys.stderr)
        sys.exit(2)
    main()
