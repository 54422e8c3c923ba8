"""End-to-end checks of the training loop: outputs, determinism, resume, NaN guard, bad
input, the CLI and Hydra sweeps. Every run is tiny (4 v 4 agents, 20-step episodes)."""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from conftest import ROOT, TINY, compose_config
from omegaconf import OmegaConf

from gamfq_trl.objectives import MeanFieldDQNLoss
from gamfq_trl.training import read_checkpoint, train
from gamfq_trl.training.episode_stats import read_episode_log

SMALL_NETS = ["algo.hidden=16", "algo.gat_hidden=16"]
# keys that must agree between two runs with the same seed (wall_time never does)
COMPARED = ("red/reward", "blue/reward", "red/kills", "blue/kills", "red/loss", "blue/loss")


def run(tmp: Path, *extra: str, name: str = "run") -> tuple[Path, list[dict]]:
    """Train with the tiny settings plus ``extra`` overrides; return the run dir and records."""
    cfg = compose_config([*TINY, *SMALL_NETS, *extra])
    run_dir = tmp / name
    train(cfg, run_dir)
    return run_dir, read_episode_log(run_dir / "episodes.jsonl")


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run ``scripts/train.py`` in a subprocess (one torch thread, wandb offline)."""
    env = {
        "PATH": "/usr/bin:/bin",
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "WANDB_MODE": "offline",
        "HOME": str(ROOT),
        "PYTHONPATH": str(ROOT),  # this checkout's package, also from a git worktree
    }
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "train.py"), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env=env,
    )


def test_two_episodes_write_checkpoints_and_episode_log(tmp_path):
    run_dir, records = run(tmp_path)
    assert (run_dir / "checkpoints" / "last.pt").is_file()
    assert (run_dir / "checkpoints" / "final.pt").is_file()
    assert [r["episode"] for r in records] == [1, 2]
    for rec in records:
        for g in ("red", "blue"):
            for key in ("reward", "kills", "survivors", "loss", "entropy", "keep_fraction"):
                assert f"{g}/{key}" in rec, f"{g}/{key} missing from {sorted(rec)}"
            assert 0 <= rec[f"{g}/survivors"] <= 4
            assert 0.0 <= rec[f"{g}/keep_fraction"] <= 1.0
        assert rec["length"] == 20
    state = read_checkpoint(run_dir / "checkpoints" / "final.pt")
    assert state["counters"]["episodes"] == 2
    assert state["config"]["algo"]["name"] == "gamfq"


def test_same_seed_same_metrics_other_seed_differs(tmp_path):
    """Same seeds -> identical rewards, kills and losses; another seed -> different ones.
    The worlds are pinned with ``env.seed`` too (see the next test for ``seed`` alone)."""
    _, a = run(tmp_path, "seed=3", "env.seed=3", name="a")
    _, b = run(tmp_path, "seed=3", "env.seed=3", name="b")
    _, c = run(tmp_path, "seed=4", "env.seed=4", name="c")
    for ra, rb in zip(a, b):
        assert {k: ra[k] for k in COMPARED} == {k: rb[k] for k in COMPARED}
    assert [{k: r[k] for k in COMPARED} for r in a] != [{k: r[k] for k in COMPARED} for r in c]


def test_top_level_seed_seeds_the_worlds():
    """conf/config.yaml: ``seed`` "seeds python, numpy, torch and the worlds"; with the env
    group's ``seed: null`` the worlds must get ``cfg.seed``, not OS entropy (otherwise two runs
    with the same ``seed=`` differ from the second episode on)."""
    from gamfq_trl.training.train import env_options

    cfg = compose_config([*TINY, "seed=3"])
    assert cfg.env.seed is None
    assert env_options(cfg)["seed"] == 3
    assert env_options(compose_config([*TINY, "seed=3", "env.seed=7"]))["seed"] == 7


def test_resume_continues_episode_counter(tmp_path):
    run_dir, first = run(tmp_path)
    assert [r["episode"] for r in first] == [1, 2]
    cfg = compose_config([*TINY, *SMALL_NETS, "train.episodes=3", f"train.resume={run_dir}"])
    train(cfg, tmp_path / "ignored")  # resume writes into the resumed run's dir
    records = read_episode_log(run_dir / "episodes.jsonl")
    assert [r["episode"] for r in records] == [1, 2, 3]
    assert records[2]["updates"] > records[1]["updates"]
    assert records[2]["env_steps"] > records[1]["env_steps"]
    assert read_checkpoint(run_dir / "checkpoints" / "last.pt")["counters"]["episodes"] == 3
    assert not (tmp_path / "ignored").exists()


@pytest.mark.parametrize("override", ["env.radius=2", "algo=mfq"])
def test_resume_with_other_config_errors(tmp_path, override):
    run_dir, _ = run(tmp_path)
    overrides = [*TINY, "algo.hidden=16", override, "train.episodes=3", f"train.resume={run_dir}"]
    if override != "algo=mfq":
        overrides.append("algo.gat_hidden=16")
    group = override.split(".")[0].split("=")[0]
    with pytest.raises(ValueError, match=f"its {group} config differs"):
        train(compose_config(overrides), run_dir)


def test_resume_without_checkpoint_errors(tmp_path):
    cfg = compose_config([*TINY, f"train.resume={tmp_path / 'nothing'}"])
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        train(cfg, tmp_path / "x")


def test_nan_loss_stops_and_keeps_last_checkpoint(tmp_path, monkeypatch):
    run_dir = tmp_path / "run"
    last = run_dir / "checkpoints" / "last.pt"
    seen: dict[str, str] = {}
    original = MeanFieldDQNLoss.forward

    def nan_after_first_checkpoint(self, tensordict):
        out = original(self, tensordict)
        if last.exists():
            seen.setdefault("hash", sha(last))
            out["loss"] = out["loss"] * float("nan")
        return out

    monkeypatch.setattr(MeanFieldDQNLoss, "forward", nan_after_first_checkpoint)
    cfg = compose_config([*TINY, *SMALL_NETS, "train.episodes=4"])
    with pytest.raises(FloatingPointError, match="loss of group 'red' is nan"):
        train(cfg, run_dir)
    assert "hash" in seen, "the NaN was never injected"
    assert sha(last) == seen["hash"], "the last good checkpoint was overwritten"
    assert read_checkpoint(last)["counters"]["episodes"] == 1
    assert not (run_dir / "checkpoints" / "final.pt").exists()


@pytest.fixture
def no_env(monkeypatch):
    """Make building an env fail loudly: validation must happen before it."""

    def boom(*args, **kwargs):
        raise AssertionError("an env was built before the config was validated")

    # the package re-exports the function ``train``, so fetch the module itself
    monkeypatch.setattr(importlib.import_module("gamfq_trl.training.train"), "make_env", boom)


@pytest.mark.parametrize(
    ("overrides", "pattern"),
    [
        (["+algo.bogus=1"], r"unknown option\(s\) \['bogus'\] for algo 'gamfq'"),
        (["train.episodes=0"], r"train\.episodes=0 must be > 0"),
        (["train.batch_size=-1"], r"train\.batch_size=-1 must be > 0"),
        (["device=tpu"], r"device='tpu' must be cpu, cuda or cuda:N"),
    ],
)
def test_bad_config_is_one_line_value_error(tmp_path, no_env, overrides, pattern):
    with pytest.raises(ValueError, match=pattern) as err:
        train(compose_config([*TINY, *overrides]), tmp_path / "run")
    assert "\n" not in str(err.value)
    assert not (tmp_path / "run").exists()


def test_unknown_algo_lists_valid_names(tmp_path, no_env):
    cfg = compose_config(TINY)
    OmegaConf.update(cfg, "algo.name", "nope")
    with pytest.raises(ValueError, match="unknown algo 'nope'") as err:
        train(cfg, tmp_path / "run")
    msg = str(err.value)
    assert "\n" not in msg
    for name in ("gamfq", "gamfq_random_gate", "iql", "mfac", "mfq", "pomfq"):
        assert name in msg


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the no-CUDA error")
def test_cuda_without_cuda_errors(tmp_path, no_env):
    with pytest.raises(ValueError, match="no CUDA device is available"):
        train(compose_config([*TINY, "device=cuda"]), tmp_path / "run")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_training_run(tmp_path):
    run_dir, records = run(tmp_path, "device=cuda")
    assert [r["episode"] for r in records] == [1, 2]
    state = read_checkpoint(run_dir / "checkpoints" / "final.pt")  # loads to CPU
    assert state["config"]["device"] == "cuda"


def test_cli_bad_input_exits_2_with_one_line_error(tmp_path):
    proc = cli(*TINY, "train.episodes=0", f"hydra.run.dir={tmp_path / 'run'}")
    assert proc.returncode == 2, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert errors == ["error: train.episodes=0 must be > 0"], proc.stderr


@pytest.mark.slow
def test_cli_unknown_option_exits_2(tmp_path):
    proc = cli(*TINY, "+algo.bogus=1", f"hydra.run.dir={tmp_path / 'run'}")
    assert proc.returncode == 2, proc.stderr
    assert any(
        line.startswith("error: unknown option(s) ['bogus']") for line in proc.stderr.splitlines()
    ), proc.stderr


def _sweep(tmp_path: Path, *extra: str) -> list[Path]:
    sweep = tmp_path / "sweep"
    proc = cli("-m", "env.radius=2,4", *TINY, *SMALL_NETS, *extra, f"hydra.sweep.dir={sweep}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    finals = sorted(sweep.glob("*/checkpoints/final.pt"))
    assert len(finals) == 2, sorted(p.name for p in sweep.iterdir())
    radii = {read_checkpoint(f)["config"]["env"]["radius"] for f in finals}
    assert radii == {2, 4}
    return finals


def test_multirun_sweep_runs_every_job(tmp_path):
    _sweep(tmp_path)


@pytest.mark.slow
def test_multirun_sweep_joblib_launcher(tmp_path):
    _sweep(tmp_path, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2")


def test_view_grid_encoder_trains_and_needs_the_env_view(tmp_path):
    run_dir, records = run(tmp_path, "env.view_grid=true", "algo.view_grid=true", name="vg")
    assert (run_dir / "checkpoints" / "final.pt").is_file() and len(records) == 2
    # the env follows algo.view_grid by default; an explicit env.view_grid=false is refused
    cfg = compose_config([*TINY, "algo.view_grid=true", "env.view_grid=false"])
    with pytest.raises(ValueError, match="env.view_grid=true"):
        train(cfg, tmp_path / "bad")


def test_view_hidden_sets_the_view_layer_width_and_defaults_to_twice_hidden():
    from gamfq_trl.algorithms import build_agent
    from gamfq_trl.envs import make_env
    from gamfq_trl.training.train import algo_options

    env = make_env(task="battle", map_size=16, n_red=3, n_blue=3, view_grid=True)
    cells = env.observation_spec["red", "view"].shape[-3:].numel()
    widths = {}
    for extra in ([], ["algo.view_hidden=24"]):
        cfg = compose_config([*TINY, "algo=mfq", "algo.hidden=16", *extra])
        agent = build_agent("mfq", env, "red", algo_options(cfg))
        view_layers = [
            m
            for m in agent.policy.modules()
            if isinstance(m, torch.nn.Linear) and m.in_features == cells
        ]
        assert len(view_layers) == 1
        widths[bool(extra)] = view_layers[0].out_features
    assert widths == {False: 32, True: 24}


def test_snapshots_are_small_and_loadable_by_name(tmp_path):
    from gamfq_trl.evaluation.runs import RunError, load_run

    run_dir, _ = run(tmp_path, "train.snapshot_every=1", "train.checkpoint_buffer=false")
    snaps = sorted(p.name for p in (run_dir / "checkpoints").glob("ep*.pt"))
    assert snaps == ["ep00001.pt", "ep00002.pt"]
    state = read_checkpoint(run_dir / "checkpoints" / "ep00001.pt")
    assert "run" not in state and state["counters"]["episodes"] == 1
    loaded = load_run(run_dir, "ep00002")
    assert set(loaded.agents) == {"red", "blue"}
    with pytest.raises(RunError, match="epNNNNN"):
        load_run(run_dir, "ep-x")


def test_paper_preset_restores_the_papers_settings():
    cfg = compose_config(["train=paper", "algo=gamfq"])
    assert cfg.train.episodes == 2000 and cfg.train.shared_network is False
    assert cfg.algo.lr == 1e-4 and cfg.algo.recurrent and cfg.algo.target == "boltzmann"
    assert not cfg.algo.view_grid and not cfg.env.view_grid
    default = compose_config(["algo=gamfq"])
    assert default.algo.view_grid and default.env.view_grid and default.algo.lr == 5e-4


def test_battle_gathering_trains_its_own_schedule():
    """``conf/schedule/default_battle_gathering.yaml`` shortens train=default to 150 episodes
    on Battle-Gathering only; the command line and train=paper still decide."""
    assert compose_config(["env=battle_gathering"]).train.episodes == 150
    for task in ("battle", "predator_prey"):
        assert compose_config([f"env={task}"]).train.episodes == 400
    assert compose_config(["env=battle_gathering", "train.episodes=400"]).train.episodes == 400
    paper = compose_config(["env=battle_gathering", "train=paper"]).train
    assert paper.episodes == 2000 and paper.exploration_episodes == 300


# the bad overrides of issue 14: each ends in one line before anything runs
BAD_OVERRIDES = {
    "algo=nosuch": r"unknown algo 'nosuch'; valid: gamfq, gamfq_random_gate, iql, mfac",
    "algo.lr=abc": r"algo\.lr: Value 'abc' of type 'str' could not be converted to Float",
    "algo.hidden=0": r"algo\.hidden=0 is not allowed",
    "algo.gumbel_tau=0": r"algo\.gumbel_tau=0\.0.* must all be > 0",
    "algo.tau=0": r"algo\.tau=0\.0 is not allowed",
    "algo.view_hidden=0": r"algo\.view_hidden=0 is not allowed",
    "algo.gat_heads=0": r"algo\.gat_heads=0 must all be > 0",
    "env.kill_reward=nan": r"kill_reward=nan is not allowed; expected a finite number",
    "env.n_red=100000": r"n_red=100000 is not allowed at map_size=\d+",
}


def _train_script():
    spec = importlib.util.spec_from_file_location("train_script", ROOT / "scripts" / "train.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("override", list(BAD_OVERRIDES))
def test_bad_override_is_one_line_error(tmp_path, no_env, override):
    """What ``scripts/train.py`` prints after ``error:``: Hydra's composition errors through
    its ``precheck``, the value checks through ``train``'s validation, before any env."""
    problem = _train_script().precheck([*TINY, override])
    if problem is None:
        with pytest.raises(ValueError) as err:
            train(compose_config([*TINY, override]), tmp_path / "run")
        problem = str(err.value)
    assert re.search(BAD_OVERRIDES[override], problem), problem
    assert "\n" not in problem
    assert not (tmp_path / "run").exists()


def test_cli_bad_override_has_no_traceback(tmp_path):
    proc = cli("algo=nosuch", f"hydra.run.dir={tmp_path / 'run'}")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "error: unknown algo 'nosuch'; valid: gamfq, gamfq_random_gate, iql, mfac, mfq, pomfq"
    ], proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize("override", list(BAD_OVERRIDES))
def test_cli_each_bad_override_is_one_line(tmp_path, override):
    proc = cli(override, "logger=none", f"hydra.run.dir={tmp_path / 'run'}")
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and re.search(BAD_OVERRIDES[override], lines[0]), proc.stderr


def test_lr_end_decays_the_learning_rate_to_its_end(tmp_path):
    run_dir, _ = run(tmp_path, "algo.lr=1e-3", "algo.lr_end=1e-4", name="lrd")
    state = read_checkpoint(run_dir / "checkpoints" / "final.pt")
    for group in state["groups"].values():  # 2 of 2 episodes done: at the end value
        assert [g["lr"] for g in group["optimizer"]["param_groups"]] == [pytest.approx(1e-4)]
    with pytest.raises(ValueError, match="lr_end"):
        train(compose_config([*TINY, "algo.lr=1e-4", "algo.lr_end=1e-3"]), tmp_path / "bad")


def test_resume_of_a_run_saved_before_an_option_existed(tmp_path):
    """A checkpoint whose algo config lacks ``share_next_mean_action`` (saved before the
    option) resumes only with the value it trained with, and the error names the option."""
    run_dir, _ = run(tmp_path)
    last = run_dir / "checkpoints" / "final.pt"
    state = torch.load(last, weights_only=False)
    del state["config"]["algo"]["share_next_mean_action"]
    (run_dir / "checkpoints" / "last.pt").parent.mkdir(exist_ok=True)
    torch.save(state, run_dir / "checkpoints" / "last.pt")
    base = [*TINY, *SMALL_NETS, "train.episodes=3", f"train.resume={run_dir}"]
    with pytest.raises(ValueError, match=r"share_next_mean_action.*share_next_mean_action=False"):
        train(compose_config([*base, "algo.share_next_mean_action=true"]), run_dir)
    train(compose_config(base), run_dir)  # the default is the value it trained with
    assert len(read_episode_log(run_dir / "episodes.jsonl")) == 3


@pytest.mark.parametrize("algo", ["gamfq", "mfac"])
def test_dueling_option_builds_a_dueling_head_and_trains(tmp_path, algo):
    from gamfq_trl.algorithms import build_agent
    from gamfq_trl.envs import make_env
    from gamfq_trl.modules import QHead
    from gamfq_trl.training.train import algo_options

    env = make_env(task="battle", map_size=16, n_red=3, n_blue=3, view_grid=True)
    heads = {}
    for flag in (False, True):
        cfg = compose_config([*TINY, f"algo={algo}", "algo.hidden=16", f"algo.dueling={flag}"])
        agent = build_agent(algo, env, "red", algo_options(cfg))
        (head,) = [m for m in agent.value_network.modules() if type(m) is QHead]
        heads[flag] = head.module.dueling
    assert heads == {False: False, True: True}
    cfg = compose_config([*TINY, f"algo={algo}", "algo.hidden=16", "algo.dueling=true"])
    train(cfg, tmp_path / "run")
    state = read_checkpoint(tmp_path / "run" / "checkpoints" / "final.pt")
    assert state["config"]["algo"]["dueling"] is True
