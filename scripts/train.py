"""Train mean-field MARL by self-play: `python scripts/train.py algo=gamfq env=predator_prey`.

Any option is a Hydra override (`env.radius=4 train.episodes=200 seed=1`); sweeps with `-m`
(`-m env.radius=2,4,6,8`, add `hydra/launcher=joblib` to run them in parallel).
"""

from __future__ import annotations

import os
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from gamfq_trl.training.config import register_configs

os.environ.setdefault("WANDB_MODE", "offline")
register_configs()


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
    main()
