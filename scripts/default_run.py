"""What ``bash scripts/run.sh [overrides]`` trains: ``scripts/train.py`` with the overrides, except
on predator-prey (``env=predator_prey``), whose default training is the two-phase recipe of
``scripts/pp_two_phase.py`` (~2 h on a 2-core CPU; runs under ``runs/pp_two_phase``, resumable
by running the same command again). One self-play run leaves both predator-prey groups below
the ``scripted`` teams; the recipe's predators and prey beat them (docs/learning.md, "The two
second phases as one team"). ``python scripts/train.py env=predator_prey`` still trains the
single run.

    python scripts/default_run.py algo=mfq                 # = scripts/train.py algo=mfq
    python scripts/default_run.py env=predator_prey seed=1 # = scripts/pp_two_phase.py --jobs 2 -- seed=1
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

SCRIPTS = Path(__file__).resolve().parent
TWO_PHASE_TASK = "env=predator_prey"


def command(overrides: list[str], python: str = sys.executable) -> list[str]:
    """The command line the default run of ``overrides`` executes."""
    if TWO_PHASE_TASK in overrides:
        rest = [o for o in overrides if o != TWO_PHASE_TASK]
        return [python, str(SCRIPTS / "pp_two_phase.py"), "--jobs", "2", "--", *rest]
    return [python, str(SCRIPTS / "train.py"), *overrides]


def main(argv: list[str] | None = None) -> int:
    """Replace this process with the default run's command (returns only if that fails)."""
    cmd = command(sys.argv[1:] if argv is None else argv)
    if cmd[1].endswith("pp_two_phase.py"):
        print(
            "predator_prey: training the two-phase recipe (scripts/pp_two_phase.py, three runs, "
            "~2 h here); `python scripts/train.py env=predator_prey` trains one self-play run",
            file=sys.stderr,
            flush=True,
        )
    os.execv(cmd[0], cmd)
    return 1  # pragma: no cover  (execv does not return)


if __name__ == "__main__":
    sys.exit(main())
