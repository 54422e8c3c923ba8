"""``scripts/run.sh`` -> ``scripts/default_run.py``: which command a default run executes."""

from __future__ import annotations

import subprocess
import sys

from conftest import load_script


def test_every_task_but_predator_prey_trains_one_run():
    script = load_script("default_run")
    cmd = script.command(["algo=mfq", "env=battle_gathering"], python="py")
    assert cmd[0] == "py" and cmd[1].endswith("train.py")
    assert cmd[2:] == ["algo=mfq", "env=battle_gathering"]
    assert script.command([], python="py")[1].endswith("train.py")


def test_predator_prey_trains_the_two_phase_recipe():
    script = load_script("default_run")
    cmd = script.command(["env=predator_prey", "seed=1", "algo=mfq"], python="py")
    assert cmd[1].endswith("pp_two_phase.py")
    assert cmd[2:] == ["--jobs", "2", "--", "seed=1", "algo=mfq"]


def test_the_recipe_is_what_runs(tmp_path):
    # a bad seed stops pp_two_phase's own argument check: proof that default_run handed over
    script = load_script("default_run").__file__
    proc = subprocess.run(
        [sys.executable, script, "env=predator_prey", "seed=x"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "two-phase recipe" in proc.stderr and "seed=x: the seed must be" in proc.stderr
    assert not any(tmp_path.iterdir())
