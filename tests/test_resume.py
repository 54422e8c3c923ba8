"""Exact resume (issue 15): a run stopped at any batch boundary (SIGTERM / SIGINT) or killed
(SIGKILL) and resumed logs every episode once, with the metrics of the run never stopped; bad
or missing checkpoints and failed writes keep the last good checkpoint."""

from __future__ import annotations

import errno
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from conftest import ROOT, TINY, compose_config
from test_training import SMALL_NETS, cli

from gamfq_trl.training import read_checkpoint, train
from gamfq_trl.training.checkpoint import CheckpointWriteError, previous_path, write_atomic
from gamfq_trl.training.episode_stats import EpisodeLog
from gamfq_trl.training.run_state import TrainingInterrupted, trim_logs

# episodes end mid-batch (20-step episodes, 7-step batches), two worlds, the opponent pool on
EXACT = [
    *TINY,
    *SMALL_NETS,
    "train.steps_per_batch=7",
    "env.num_envs=2",
    "train.opponent_pool=2",
    "train.pool_every=1",
    "train.pool_probability=0.5",
    "train.checkpoint_every=0",
    "train.episodes=8",
]


def rows(run_dir: Path) -> list[dict]:
    """Every line of ``episodes.jsonl`` (repeats included), without the wall time."""
    lines = (run_dir / "episodes.jsonl").read_text().splitlines()
    out = [json.loads(line) for line in lines if line.strip()]
    for rec in out:
        rec.pop("wall_time")
    return out


def signal_at(monkeypatch, episode: int, signum: int) -> None:
    """Send ``signum`` to this process right after ``episode`` is logged."""
    write = EpisodeLog.write

    def write_then_signal(self, record):
        write(self, record)
        if record["episode"] == episode:
            os.kill(os.getpid(), signum)

    monkeypatch.setattr(EpisodeLog, "write", write_then_signal)


SHARED = [o for o in EXACT if "pool" not in o] + ["train.shared_network=true"]


@pytest.mark.parametrize(
    "signum, opts",
    [(signal.SIGTERM, EXACT), (signal.SIGINT, EXACT), (signal.SIGTERM, SHARED)],
    ids=["sigterm", "sigint", "sigterm-shared-network"],
)
def test_signal_saves_a_checkpoint_and_the_resume_is_exact(tmp_path, monkeypatch, signum, opts):
    # what was installed before (a shell started in the background ignores SIGINT)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    train(compose_config(opts), tmp_path / "full")
    signal_at(monkeypatch, 3, signum)
    with pytest.raises(TrainingInterrupted, match=f"stopped by {signum.name} after episode"):
        train(compose_config(opts), tmp_path / "cut")
    monkeypatch.undo()
    assert {s: signal.getsignal(s) for s in handlers} == handlers  # handlers restored
    state = read_checkpoint(tmp_path / "cut" / "checkpoints" / "last.pt")
    stopped = state["counters"]["episodes"]
    assert stopped >= 3 and [r["episode"] for r in rows(tmp_path / "cut")] == list(
        range(1, stopped + 1)
    )
    assert not (tmp_path / "cut" / "checkpoints" / "final.pt").exists()
    train(compose_config([*opts, f"train.resume={tmp_path / 'cut'}"]), tmp_path / "ignored")
    assert rows(tmp_path / "cut") == rows(tmp_path / "full")


def test_resume_drops_rows_logged_after_the_checkpoint(tmp_path, monkeypatch):
    """A run killed between checkpoints logged episodes past its last.pt: they are dropped
    (episodes.jsonl and CSV scalars) and played again, identically."""
    opts = [*EXACT, "train.checkpoint_every=2", "logger=csv"]
    train(compose_config(opts), tmp_path / "full")
    run_dir = tmp_path / "cut"
    signal_at(monkeypatch, 6, signal.SIGTERM)
    with pytest.raises(TrainingInterrupted):
        train(compose_config(opts), run_dir)
    monkeypatch.undo()
    # roll the run back to its previous checkpoint, as if killed after episode 6 was logged
    ckpt = run_dir / "checkpoints"
    assert read_checkpoint(ckpt / "last.prev.pt")["counters"]["episodes"] < 6
    os.replace(ckpt / "last.prev.pt", ckpt / "last.pt")
    train(compose_config([*opts, f"train.resume={run_dir}"]), run_dir)
    assert rows(run_dir) == rows(tmp_path / "full")
    for csv in (run_dir / "logs").glob("*/scalars/red/reward.csv"):
        steps = [int(line.split(",")[0]) for line in csv.read_text().splitlines()]
        assert steps == list(range(1, 9))


def test_trim_logs_drops_a_line_cut_mid_write(tmp_path):
    log = tmp_path / "episodes.jsonl"
    log.write_text('{"episode": 1}\n{"episode": 2}\n{"episode": 3}\n{"epis')
    trim_logs(tmp_path, 2)
    assert log.read_text() == '{"episode": 1}\n{"episode": 2}\n'


def run_dir_with_two_checkpoints(tmp_path: Path, monkeypatch) -> Path:
    """A run stopped by SIGTERM after episode 2: last.pt at episode 2, last.prev.pt at 1."""
    signal_at(monkeypatch, 2, signal.SIGTERM)
    with pytest.raises(TrainingInterrupted):
        train(compose_config([*TINY, *SMALL_NETS, "train.episodes=3"]), tmp_path / "run")
    monkeypatch.undo()
    return tmp_path / "run"


def test_finished_run_keeps_only_last_pt(tmp_path):
    train(compose_config([*TINY, *SMALL_NETS]), tmp_path / "run")
    names = sorted(p.name for p in (tmp_path / "run" / "checkpoints").iterdir())
    assert names == ["best.pt", "final.pt", "last.pt"]


@pytest.mark.parametrize("damage", ["truncated", "missing"])
def test_bad_last_checkpoint_falls_back_to_the_previous_one(tmp_path, capfd, monkeypatch, damage):
    run_dir = run_dir_with_two_checkpoints(tmp_path, monkeypatch)
    last = run_dir / "checkpoints" / "last.pt"
    prev_episode = read_checkpoint(previous_path(last))["counters"]["episodes"]
    if damage == "truncated":
        data = last.read_bytes()
        last.write_bytes(data[: len(data) // 2])
    else:
        last.unlink()
    capfd.readouterr()
    train(
        compose_config([*TINY, *SMALL_NETS, "train.episodes=4", f"train.resume={run_dir}"]),
        tmp_path,
    )
    err = [line for line in capfd.readouterr().err.splitlines() if "warning:" in line]
    assert len(err) == 1 and f"resuming from {previous_path(last)} instead" in err[0]
    assert [r["episode"] for r in rows(run_dir)] == [1, 2, 3, 4]
    assert prev_episode == 1
    assert read_checkpoint(last)["counters"]["episodes"] == 4
    assert not previous_path(last).exists()  # the run finished


def test_no_readable_checkpoint_is_a_one_line_error(tmp_path, monkeypatch):
    run_dir = run_dir_with_two_checkpoints(tmp_path, monkeypatch)
    ckpt = run_dir / "checkpoints"
    resume = compose_config([*TINY, *SMALL_NETS, "train.episodes=4", f"train.resume={run_dir}"])
    (ckpt / "last.pt").write_bytes(b"\x00" * 100)
    (ckpt / "last.prev.pt").write_bytes(b"\x00" * 100)
    with pytest.raises(ValueError, match="last.pt is not a readable") as err:
        train(resume, tmp_path / "x")
    assert "\n" not in str(err.value)
    (ckpt / "last.pt").unlink()
    (ckpt / "last.prev.pt").unlink()
    with pytest.raises(FileNotFoundError, match="no checkpoint at") as err:
        train(resume, tmp_path / "x")
    assert "\n" not in str(err.value)


def enospc_after(monkeypatch, n_good: int) -> None:
    """``torch.save`` works ``n_good`` times, then writes half a file and fails (disk full)."""
    save, calls = torch.save, {"n": 0}

    def save_or_fail(obj, f, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] > n_good:
            f.write(b"partial")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return save(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", save_or_fail)


def test_failed_write_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "last.pt"
    write_atomic({"a": 1}, path, keep_previous=True)
    write_atomic({"a": 2}, path, keep_previous=True)
    enospc_after(monkeypatch, 0)
    with pytest.raises(CheckpointWriteError, match="No space left on device") as err:
        write_atomic({"a": 3}, path, keep_previous=True)
    assert "\n" not in str(err.value) and "previous checkpoint is kept" in str(err.value)
    monkeypatch.undo()
    assert torch.load(path)["a"] == 2 and torch.load(previous_path(path))["a"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.prev.pt", "last.pt"]


def test_torch_zip_writer_failure_is_a_checkpoint_write_error(tmp_path, monkeypatch):
    """A full disk inside torch's zip writer surfaces as a RuntimeError, not an OSError (seen
    on a CI machine: "[enforce fail at inline_container.cc:672] . unexpected pos ...")."""
    path = tmp_path / "last.pt"
    write_atomic({"a": 1}, path)

    def fail(obj, f, *args, **kwargs):
        f.write(b"partial")
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 290 vs 2")

    monkeypatch.setattr(torch, "save", fail)
    with pytest.raises(CheckpointWriteError, match="unexpected pos 290 vs 2.*previous checkpoint"):
        write_atomic({"a": 2}, path)
    monkeypatch.undo()
    assert torch.load(path)["a"] == 1 and not list(tmp_path.glob("*.tmp"))


def test_full_disk_during_training_stops_with_the_last_checkpoint_loadable(tmp_path, monkeypatch):
    enospc_after(monkeypatch, 2)  # checkpoints after episodes 1 and 2 are written, then none
    with pytest.raises(CheckpointWriteError, match="could not write checkpoint .*last.pt"):
        train(compose_config([*TINY, *SMALL_NETS, "train.episodes=4"]), tmp_path / "run")
    monkeypatch.undo()
    ckpt = tmp_path / "run" / "checkpoints"
    assert read_checkpoint(ckpt / "last.pt")["counters"]["episodes"] == 2
    assert not list(ckpt.glob("*.tmp"))


def cli_popen(run_dir: Path, *args: str) -> subprocess.Popen:
    env = {
        "PATH": "/usr/bin:/bin",
        "OMP_NUM_THREADS": "1",
        "WANDB_MODE": "offline",
        "HOME": str(ROOT),
        "PYTHONPATH": str(ROOT),
    }
    return subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "train.py"), *args, f"hydra.run.dir={run_dir}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env=env,
    )


def wait_for_episode(proc: subprocess.Popen, run_dir: Path, episode: int, ckpt: bool) -> None:
    """Poll until ``episode`` is logged (and, with ``ckpt``, a last.pt exists)."""
    deadline = time.time() + 120
    log, last = run_dir / "episodes.jsonl", run_dir / "checkpoints" / "last.pt"
    while time.time() < deadline and proc.poll() is None:
        n = len(log.read_text().splitlines()) if log.exists() else 0
        if n >= episode and (last.exists() or not ckpt):
            return
        time.sleep(0.01)
    raise AssertionError(f"run ended or stalled before episode {episode}: {proc.poll()}")


CLI = [
    *TINY,
    "algo=mfq",
    "algo.hidden=16",
    "env.max_steps=30",
    "train.steps_per_batch=7",
    "train.threads=1",
    "train.eval_every=0",
    "seed=5",
]


def test_cli_sigterm_checkpoints_and_exits_with_one_line(tmp_path):
    opts = [*CLI, "train.episodes=400", "train.checkpoint_every=0"]
    proc = cli_popen(tmp_path / "run", *opts)
    wait_for_episode(proc, tmp_path / "run", 2, ckpt=False)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    last_line = err.strip().splitlines()[-1]
    assert last_line.startswith("stopped by SIGTERM after episode"), err
    assert f"train.resume={tmp_path / 'run'}" in last_line
    state = read_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    assert state["counters"]["episodes"] == len(rows(tmp_path / "run"))


@pytest.mark.slow
def test_cli_sigkill_at_a_random_episode_then_resume_equals_the_uninterrupted_run(tmp_path):
    """A real training process killed with SIGKILL at a random episode after a checkpoint,
    resumed with ``train.resume``: each episode is logged once, with the uninterrupted run's
    rewards, kills, survivors, losses, entropies and counters."""
    total = 24
    opts = [*CLI, f"train.episodes={total}", "train.checkpoint_every=3"]
    kill_at = random.Random().randint(4, total - 6)
    full = cli_popen(tmp_path / "full", *opts)
    cut = cli_popen(tmp_path / "cut", *opts)
    wait_for_episode(cut, tmp_path / "cut", kill_at, ckpt=True)
    cut.kill()
    cut.wait(timeout=30)
    assert cut.returncode == -signal.SIGKILL, f"run ended before the kill at {kill_at}"
    assert full.wait(timeout=300) == 0, full.stderr.read()
    logged = len(rows(tmp_path / "cut"))
    resume = [f"train.resume={tmp_path / 'cut'}", f"hydra.run.dir={tmp_path / 'hydra'}"]
    proc = cli(*opts, *resume, timeout=300)
    assert proc.returncode == 0, proc.stderr
    got, want = rows(tmp_path / "cut"), rows(tmp_path / "full")
    assert [r["episode"] for r in got] == list(range(1, total + 1)), (kill_at, logged)
    assert got == want, f"killed after episode {kill_at} ({logged} logged)"


def test_checkpoints_from_before_the_modules_were_named_still_load():
    """Checkpoints with positional keys (``q_network_params.module.4.module.att_self``, before
    the modules were named) load into today's agents, and the policy snapshots with them."""
    from gamfq_trl.algorithms import build_agent
    from gamfq_trl.envs import make_env
    from gamfq_trl.training.checkpoint import load_agents, named_keys

    env = make_env("battle", n_red=4, n_blue=4, map_size=16, max_steps=20)
    agents = {"red": build_agent("gamfq", env, "red", {"hidden": 8, "recurrent": True})}
    names = list(agents["red"].value_network.module)  # encoder, lstm, message, gat, ...

    def positional(state: dict, renames: dict[str, str]) -> dict:
        out = {}
        for key, value in state.items():
            for new, old in renames.items():
                key = key.replace(new, old)
            out[key] = value
        return out

    new = {k: v.clone() for k, v in agents["red"].loss.state_dict().items()}
    old = positional(
        new, {f"params.module.{n}.": f"params.module.{i}." for i, n in enumerate(names)}
    )
    assert "q_network_params.module.4.module.norm.weight" in old  # the hard attention
    old = {k: v + 1.0 if v.is_floating_point() else v for k, v in old.items()}
    load_agents({"groups": {"red": {"loss": old, "optimizer": None}}}, agents)
    for k, v in agents["red"].loss.state_dict().items():
        if v.is_floating_point():
            torch.testing.assert_close(v, new[k] + 1.0)
    policy = agents["red"].policy.state_dict()
    renames = {f"value_network.module.{n}.": f"0.module.{i}." for i, n in enumerate(names)}
    old_policy = positional(policy, {**renames, "module.selector.": "module.1."})
    assert "module.0.module.0.module.mlp.0.weight" in old_policy
    assert list(named_keys(old_policy, policy)) == list(policy)


def test_saved_replay_buffer_holds_only_its_filled_rows(tmp_path):
    """A buffer 10% full saves ~10% of its capacity, and loads back to the same rows and the
    same samples (the unfilled rows are never sampled)."""
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from gamfq_trl.training.run_state import compact_buffer_state, expand_buffer_state

    def buffer():
        return TensorDictReplayBuffer(storage=LazyTensorStorage(1000), batch_size=8)

    full = buffer()
    full.extend(TensorDict({"obs": torch.randn(100, 64), "n": {"a": torch.randn(100, 3)}}, [100]))
    torch.save(full.state_dict(), tmp_path / "full.pt")
    torch.save(compact_buffer_state(full.state_dict()), tmp_path / "compact.pt")
    assert (tmp_path / "compact.pt").stat().st_size < 0.15 * (tmp_path / "full.pt").stat().st_size
    restored = buffer()
    restored.load_state_dict(expand_buffer_state(torch.load(tmp_path / "compact.pt")))
    assert len(restored) == 100 and restored.storage._storage.shape == (1000,)
    assert (restored.storage._storage[:100] == full.storage._storage[:100]).all()
    torch.manual_seed(3)
    a = full.sample()
    torch.manual_seed(3)
    b = restored.sample()
    assert (a == b).all()
    restored.extend(TensorDict({"obs": torch.ones(5, 64), "n": {"a": torch.ones(5, 3)}}, [5]))
    assert len(restored) == 105 and (restored.storage._storage["obs"][100:105] == 1).all()


def test_a_run_saved_before_an_option_existed_resumes_with_its_legacy_value(tmp_path):
    """A checkpoint whose algo config lacks an option added later (``LEGACY_OPTIONS``)
    resumes with the value it trained with, and only with that one (one-line error else)."""
    from gamfq_trl.training.train import LEGACY_OPTIONS

    opts = [*TINY, *SMALL_NETS, "algo=gamfq", "train.episodes=1"]
    run_dir = tmp_path / "run"
    train(compose_config(opts), run_dir)
    last = run_dir / "checkpoints" / "last.pt"
    state = read_checkpoint(last)
    for name in LEGACY_OPTIONS["algo"]:
        del state["config"]["algo"][name]  # as saved before the option existed
    torch.save(state, last)
    more = [*opts[:-1], "train.episodes=2", f"train.resume={run_dir}"]
    with pytest.raises(ValueError, match=r"differs from this run's in gate_warmup;") as err:
        train(compose_config([*more, "algo.gate_warmup=0.5"]), tmp_path / "x")
    assert "algo.gate_warmup=0.0" in str(err.value) and "\n" not in str(err.value)
    train(compose_config(more), tmp_path / "x")
    assert [r["episode"] for r in rows(run_dir)] == [1, 2]


def test_an_option_missing_from_the_saved_config_is_named_even_where_ours_is_none(tmp_path):
    """An option the checkpoint lacks (and no legacy value covers) differs from ours even
    when ours is ``None``: the one-line error names it instead of an empty list."""
    opts = [*TINY, *SMALL_NETS, "algo=gamfq", "train.episodes=1"]
    run_dir = tmp_path / "run"
    train(compose_config(opts), run_dir)
    last = run_dir / "checkpoints" / "last.pt"
    state = read_checkpoint(last)
    assert state["config"]["algo"]["reward_scale"] is None
    del state["config"]["algo"]["reward_scale"]
    torch.save(state, last)
    more = [*opts[:-1], "train.episodes=2", f"train.resume={run_dir}"]
    with pytest.raises(ValueError, match=r"differs from this run's in reward_scale;") as err:
        train(compose_config(more), tmp_path / "x")
    assert "algo.reward_scale='<not set>'" in str(err.value)
