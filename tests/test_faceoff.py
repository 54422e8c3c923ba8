"""Face-off, round-robin, report and render: tiny end-to-end runs (seconds on 2 cores)."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import shutil
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from gamfq_trl.evaluation.faceoff import FaceoffResult, faceoff, load_faceoff_json
from gamfq_trl.evaluation.runs import RunError, load_run
from gamfq_trl.evaluation.stats import wilson_interval
from gamfq_trl.evaluation.tournament import round_robin, tournament_from_matches

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]


def _train(out: Path, algo: str, task: str = "battle", seed: int = 0, **env) -> Path:
    from gamfq_trl.training import train
    from gamfq_trl.training.config import TrainConfig, algo_schema

    acfg = OmegaConf.to_container(OmegaConf.structured(algo_schema(algo)))
    tcfg = TrainConfig(
        episodes=2, warmup_steps=10, steps_per_batch=20, checkpoint_every=0, threads=1
    )
    cfg = OmegaConf.create(
        {
            "env": {"task": task, "max_steps": 20, **env},
            "algo": acfg,
            "logger": {"backend": "none"},
            "train": OmegaConf.structured(tcfg),
            "seed": seed,
            "device": "cpu",
        }
    )
    train(cfg, out)
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two 2-episode battle runs (GAMFQ with R=4, MFQ default R) and a predator-prey run."""
    root = tmp_path_factory.mktemp("evalruns")
    return {
        "gamfq": _train(root / "runs" / "gamfq_s0", "gamfq", radius=4),
        "mfq": _train(root / "runs" / "mfq_s0", "mfq", seed=1),
        "pp": _train(root / "pp" / "mfq_pp", "mfq", task="predator_prey"),
    }


def _script(name: str):
    spec = importlib.util.spec_from_file_location(
        f"_script_{name}", ROOT / "scripts" / f"{name}.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_faceoff_between_runs_swaps_sides(runs: dict[str, Path], tmp_path: Path) -> None:
    res = faceoff(runs["gamfq"], runs["mfq"], rounds=6, num_envs=3, seed=0, progress=False)
    assert res.rounds == 6 and [r["half"] for r in res.records] == [1, 1, 1, 2, 2, 2]
    assert [r["side1_group"] for r in res.records] == ["red"] * 3 + ["blue"] * 3
    for r in res.records:
        own = "a" if r["half"] == 1 else "b"
        other = "b" if own == "a" else "a"
        assert r["side1_reward"] == r[f"reward_{own}"]
        assert r["side2_survivors"] == r[f"survivors_{other}"]
        assert 1 <= r["length"] <= 20
    s = res.summary()
    assert s["wins"] + s["draws"] + s["losses"] == 6
    assert 0.0 <= s["win_low"] <= s["win_rate"] <= s["win_high"] <= 1.0
    back = load_faceoff_json(res.to_json(tmp_path / "f.json"))
    assert back.summary() == s
    csv = res.to_csv(tmp_path / "f.csv").read_text().splitlines()
    assert len(csv) == 7 and "side1_result" in csv[0]


def test_saved_policy_plays_as_the_run(runs: dict[str, Path], tmp_path: Path) -> None:
    from gamfq_trl.evaluation.runs import save_policy

    run = load_run(runs["gamfq"])
    published = tmp_path / "published" / "gamfq_s0"
    path = save_policy(run, published / "checkpoints" / "policy.pt")
    # no optimizer state and one copy of the weights instead of two (online and target)
    assert path.stat().st_size < 0.4 * (runs["gamfq"] / "checkpoints" / "final.pt").stat().st_size
    saved = {g: v["loss"] for g, v in torch.load(path, weights_only=False)["groups"].items()}
    red, blue = (run.agents[g].loss.state_dict() for g in ("red", "blue"))
    assert all(torch.equal(red[k], blue[k]) for k in red)  # battle: the teams share a network
    assert all(
        saved["red"][k].untyped_storage().data_ptr()
        == saved["blue"][k].untyped_storage().data_ptr()
        for k in saved["red"]
    )
    back = load_run(published)  # a run dir holding only policy.pt loads as its final networks
    assert back.which == "policy" and back.algo == run.algo and back.config == run.config
    other = load_run(runs["gamfq"], weights="online" if run.weights == "target" else "target")
    differs = False
    for group, agent in run.agents.items():
        want, got = agent.loss.state_dict(), back.agents[group].loss.state_dict()
        assert set(got) == set(want)
        for key, value in want.items():
            if not key.startswith("target_"):
                assert torch.equal(got[key], value), key
        alt = other.agents[group].loss.state_dict()
        differs |= any(not torch.equal(alt[k], v) for k, v in want.items() if k in alt)
    assert differs  # the two copies differ: the file holds the ones the run plays with
    opts = dict(rounds=2, num_envs=1, seed=3, progress=False)
    assert faceoff(back, "random", **opts).records == faceoff(run, "random", **opts).records
    with pytest.raises(RunError, match="fixed opponent"):
        save_policy(load_run("random"), tmp_path / "random.pt")


def test_random_vs_scripted() -> None:
    res = faceoff(
        "random",
        "scripted",
        task="battle",
        task_options={"max_steps": 100},
        rounds=10,
        num_envs=5,
        progress=False,
    )
    s = res.summary()
    assert s["losses"] >= 8, s  # scripted (side 2) wins nearly every round
    assert s["side2_mean_survivors"] > s["side1_mean_survivors"]
    assert s["side2_attack_accuracy"] > s["side1_attack_accuracy"]
    assert s["side2_reach_use"] == 1.0  # scripted attacks whenever an enemy is in reach
    assert "attack accuracy" in res.format_summary()
    # long labels widen the table instead of being cut (a cut "gamfq_random_gate" read "mfq...")
    long = dataclasses.replace(res, side1="gamfq_random_gate/seed0/s0_and_then_some")
    table = long.format_summary().splitlines()
    assert long.side1 in table[2]
    # the columns stay aligned (the last three lines: win rate, tie-breaks, halves)
    assert len({len(line) for line in table[1:-3]}) == 1, table
    assert table[-2].startswith("decided on reward at equal survivors")


def test_chaser_attacks_only_edge_adjacent_enemies(tmp_path: Path) -> None:
    res = faceoff(
        "chaser",
        "random",
        task="battle",
        task_options={"max_steps": 40},
        rounds=4,
        num_envs=2,
        progress=False,
    )
    s = res.summary()
    assert s["wins"] == 4, s
    assert s["side1_attack_accuracy"] == 1.0
    # it leaves a diagonal enemy alone (steps beside it), so it misses some reach
    assert 0.3 < s["side1_reach_use"] < 1.0
    assert all(r["side1_hits"] == r["side1_attacks"] > 0 for r in res.records)
    assert all(r["side2_hits"] <= r["side2_attacks"] for r in res.records)
    # a face-off JSON written before the attack counts loads with the rates undefined
    path = res.to_json(tmp_path / "old.json")
    old = json.loads(path.read_text())
    for r in old["records"]:
        for k in [k for k in r if k.endswith(("attacks", "hits", "reach"))]:
            del r[k]
    path.write_text(json.dumps(old))
    back = load_faceoff_json(path).summary()
    assert back["side1_attack_accuracy"] is None and back["side2_reach_use"] is None


def test_predator_prey_rates_skip_prey() -> None:
    res = faceoff(
        "chaser",
        "scripted",
        task="predator_prey",
        task_options={"max_steps": 20},
        rounds=2,
        num_envs=1,
        progress=False,
    )
    for r in res.records:
        prey = "side1" if r["side1_group"] == "prey" else "side2"
        assert r[f"{prey}_attacks"] == r[f"{prey}_reach"] == 0
    s = res.summary()
    assert s["side1_attack_accuracy"] == 1.0  # the chaser's predators, in half 1


def test_bad_inputs_one_line_errors(runs: dict[str, Path], tmp_path: Path) -> None:
    cases = []
    missing = tmp_path / "nope"
    cases.append((missing, "no such run directory"))
    afile = runs["gamfq"] / "episodes.jsonl"
    cases.append((afile, "not a directory"))
    empty = tmp_path / "empty"
    empty.mkdir()
    cases.append((empty, "no checkpoints"))
    bad = tmp_path / "bad"
    shutil.copytree(runs["gamfq"], bad)
    (bad / "checkpoints" / "final.pt").write_bytes(b"\x00garbage" * 50)
    cases.append((bad, "corrupted checkpoint"))
    for path, what in cases:
        with pytest.raises(RunError) as err:
            load_run(path)
        msg = str(err.value)
        assert what in msg and str(path) in msg and "\n" not in msg, msg
    with pytest.raises(RunError) as err:
        faceoff(runs["gamfq"], runs["pp"], rounds=2, progress=False)
    msg = str(err.value)
    assert "different tasks" in msg and str(runs["pp"]) in msg and "\n" not in msg
    with pytest.raises(RunError, match="--task"):
        faceoff("random", "scripted", rounds=2, progress=False)


def test_faceoff_cli_fails_fast(runs: dict[str, Path], tmp_path: Path, capsys) -> None:
    cli = _script("faceoff")
    assert cli.main([str(tmp_path / "nope"), "random", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "nope" in err
    assert cli.main([str(runs["gamfq"]), str(runs["pp"]), "--out", str(tmp_path)]) == 2
    out = tmp_path / "res"
    rc = cli.main(
        [str(runs["gamfq"]), "scripted", "--rounds", "2", "--out", str(out), "--no-progress"]
    )
    assert rc == 0 and len(list(out.glob("*.json"))) == 1 and len(list(out.glob("*.csv"))) == 1


def test_faceoff_cli_env_overrides(runs: dict[str, Path], tmp_path: Path, capsys) -> None:
    # a run scored on other rewards than it trained with (Battle-Gathering's food reward)
    cli = _script("faceoff")
    for bad in ("kill_reward", "kill_reward=abc", "bogus=1"):
        assert cli.main([str(runs["mfq"]), "chaser", "--env", bad, "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and bad.split("=")[0] in err
    assert not list(tmp_path.glob("*.json"))  # nothing played
    args = [str(runs["mfq"]), "chaser", "--rounds", "2", "--no-progress", "--out", str(tmp_path)]
    capsys.readouterr()
    assert cli.main([*args, "--env", "kill_reward=7.5", "--env", "max_steps=10"]) == 0
    err = capsys.readouterr().err.strip()  # a reward is also an input: say so, in one line
    assert err.startswith("note: --env kill_reward also") and "\n" not in err
    (js,) = tmp_path.glob("*.json")
    played = json.loads(js.read_text())
    assert played["env_options"]["kill_reward"] == 7.5
    assert all(r["length"] <= 10 for r in played["records"])
    assert _script("faceoff").reward_note({"max_steps": 10}) is None


def test_faceoff_cli_snapshot_gets_its_own_files(runs: dict[str, Path], tmp_path: Path) -> None:
    # scoring a snapshot after the final must not overwrite the final's figures
    cli = _script("faceoff")
    args = [str(runs["mfq"]), "chaser", "--rounds", "2", "--no-progress", "--out", str(tmp_path)]
    assert cli.main(args) == 0
    assert cli.main([*args, "--which", "last"]) == 0
    names = sorted(p.name for p in tmp_path.glob("*.json"))
    assert len(names) == 2 and sum("_last_vs_" in n for n in names) == 1, names


def test_round_robin_three_entries(runs: dict[str, Path], tmp_path: Path) -> None:
    t = round_robin(
        [runs["gamfq"], runs["mfq"], "scripted"],
        rounds=2,
        num_envs=1,
        n_boot=20,
        progress=False,
        save_dir=tmp_path / "faceoffs",
    )
    assert len(t.matches) == 3
    assert len(t.paper_elo) == 6  # 3 algorithm pairs x 2 rows
    assert {r["group1"] for r in t.paper_elo} == {1, 2}
    assert len(t.ratings["run"]) == 3 and len(t.ratings["algo"]) == 3
    for r in t.ratings["run"]:
        assert r["low"] <= r["rating"] <= r["high"]
    md, js = t.write(tmp_path)
    text = md.read_text()
    assert "ELO Score1" in text and "GAMFQ-1" in text and "Bradley-Terry" in text
    assert len(json.loads(js.read_text())["matches"]) == 3
    assert len(list((tmp_path / "faceoffs").glob("faceoff_*.json"))) == 3
    # with the cache named, the matches are references to its files, read back the same
    from gamfq_trl.evaluation.tournament import load_tournament_json

    full = js.stat().st_size
    _, js = t.write(tmp_path, stem="rr_refs", match_dir=tmp_path / "faceoffs")
    refs = json.loads(js.read_text())["matches"]
    assert all(set(m) == {"side1", "side2", "rounds", "file"} for m in refs)
    assert js.stat().st_size < full / 2
    back = load_tournament_json(js)
    assert [m.records for m in back.matches] == [m.records for m in t.matches]
    assert back.ratings == json.loads(json.dumps(t.ratings)) and back.entries == t.entries
    (tmp_path / "faceoffs" / Path(refs[0]["file"]).name).unlink()  # a cache file gone
    _, js = t.write(tmp_path, stem="rr_refs", match_dir=tmp_path / "faceoffs")
    assert "records" in json.loads(js.read_text())["matches"][0]  # written out in full again


def test_tournament_from_some_of_the_matches(runs: dict[str, Path], tmp_path: Path) -> None:
    full = round_robin(
        [runs["gamfq"], runs["mfq"], "scripted"], rounds=2, num_envs=1, n_boot=5, progress=False
    )
    algos = full.algos
    part = tournament_from_matches(full.matches[:2], full.entries, algos, full.task, n_boot=5)
    assert len(part.matches) == 2 and part.entries == full.entries
    assert {r["name"] for r in part.ratings["run"]} == set(full.entries)  # still connected
    missing = {(m.side1, m.side2) for m in full.matches[2:]}
    a, b = missing.pop()
    assert part.win_matrix()[a].get(b) is None
    assert "**2 of 3 pairs played**" in part.to_markdown()
    assert "pairs played" not in full.to_markdown()
    with pytest.raises(ValueError, match="not among the entries"):
        tournament_from_matches(full.matches, full.entries[:2], algos, full.task)


def test_round_robin_that_gains_an_entry_replays_only_the_new_pairs(
    runs: dict[str, Path], tmp_path: Path, monkeypatch
) -> None:
    import gamfq_trl.evaluation.tournament as tournament

    played = []
    real = tournament.faceoff

    def counting(a, b, **kw):
        played.append((a.label, b.label))
        return real(a, b, **kw)

    monkeypatch.setattr(tournament, "faceoff", counting)
    opts = dict(rounds=2, num_envs=1, n_boot=5, progress=False, save_dir=tmp_path / "fo")
    round_robin([runs["gamfq"], runs["mfq"]], **opts)
    assert len(played) == 1
    t = round_robin(["scripted", runs["gamfq"], runs["mfq"]], **opts)
    # scripted now comes first, so list positions moved; the gamfq v mfq match is reused
    assert len(played) == 3 and len(t.matches) == 3
    assert all("scripted" in pair for pair in played[1:])


def test_round_robin_takes_a_pair_another_process_cached_meanwhile(
    runs: dict[str, Path], tmp_path: Path, monkeypatch
) -> None:
    """Two `evaluate` processes on one cache: a pair the other one finished after this one
    drew up its list is read from the cache, not played again."""
    import gamfq_trl.evaluation.tournament as tournament

    entries = [runs["gamfq"], runs["mfq"], "scripted"]
    opts = dict(rounds=2, num_envs=1, n_boot=5, progress=False)
    full = round_robin(entries, save_dir=tmp_path / "other", **opts)
    last = (
        tmp_path
        / "other"
        / tournament.pair_cache_name(full.matches[2].side1, full.matches[2].side2)
    )
    assert last.is_file()
    played = []
    real = tournament.faceoff

    def other_process_finishes_the_last_pair(a, b, **kw):
        played.append((a.label, b.label))
        shutil.copy(last, tmp_path / "fo" / last.name)
        return real(a, b, **kw)

    (tmp_path / "fo").mkdir()
    monkeypatch.setattr(tournament, "faceoff", other_process_finishes_the_last_pair)
    t = round_robin(entries, save_dir=tmp_path / "fo", **opts)
    assert played == [(m.side1, m.side2) for m in full.matches[:2]]
    assert [m.to_dict() for m in t.matches] == [m.to_dict() for m in full.matches]
    assert not list((tmp_path / "fo").glob(".*.tmp"))  # written whole, then renamed


def test_play_round_robin_plays_the_pairs_round_robin_rates(
    runs: dict[str, Path], tmp_path: Path, monkeypatch
) -> None:
    import gamfq_trl.evaluation.tournament as tournament

    entries = [runs["gamfq"], runs["mfq"], "scripted"]
    opts = dict(rounds=2, num_envs=1, progress=False, save_dir=tmp_path / "fo")
    sides, task, matches = tournament.play_round_robin(entries, **opts)
    assert [s.label for s in sides][2] == "scripted" and task == "battle"
    assert [(m.side1, m.side2) for m in matches] == [
        (sides[i].label, sides[j].label) for i, j in ((0, 1), (0, 2), (1, 2))
    ]

    def no_rating(*a, **kw):  # play_round_robin must not fit ratings
        raise AssertionError("rated")

    monkeypatch.setattr(tournament, "rating_tables", no_rating)
    tournament.play_round_robin(entries, **opts)  # from the cache now, still unrated
    monkeypatch.undo()
    t = round_robin(entries, n_boot=5, **opts)  # the same matches, from the cache
    assert [m.to_dict() for m in t.matches] == [m.to_dict() for m in matches]


def test_round_robin_in_two_processes_equals_one(runs: dict[str, Path], tmp_path: Path) -> None:
    entries = [runs["gamfq"], runs["mfq"], "scripted"]
    opts = dict(rounds=2, num_envs=1, n_boot=5, progress=False)
    one = round_robin(entries, save_dir=tmp_path / "one", **opts)
    two = round_robin(entries, save_dir=tmp_path / "two", jobs=2, **opts)
    assert [m.to_dict() for m in one.matches] == [m.to_dict() for m in two.matches]
    assert len(list((tmp_path / "two").glob("faceoff_*.json"))) == 3
    with pytest.raises(ValueError, match="needs save_dir"):
        round_robin(entries, jobs=2, **opts)


def test_report_markdown_and_pngs(runs: dict[str, Path], tmp_path: Path) -> None:
    folder = tmp_path / "runs"
    shutil.copytree(runs["gamfq"].parent, folder)
    rc = _script("report").main([str(folder), "--faceoff-rounds", "2", "--num-envs", "1"])
    assert rc == 0
    md = (folder / "report.md").read_text()
    assert "## Runs" in md and "gamfq_s0" in md and "mfq_s0" in md
    assert "Radius ablation" in md and "Face-offs" in md
    pngs = {p.name for p in folder.glob("*.png")}
    assert {"curves_battle_team.png", "faceoff_bars.png", "radius_ablation_battle.png"} <= pngs
    for name in pngs:
        assert f"]({name})" in md


def test_report_embeds_study_summaries_with_their_own_figures(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    """A study's summary.md names its figures beside it; embedded in the report one folder
    up, the links must point there, not at the report's own files of the same name."""
    import re

    folder = tmp_path / "study"
    shutil.copytree(runs["gamfq"].parent, folder / "runs")
    sub = folder / "radius" / "battle"
    sub.mkdir(parents=True)
    (sub / "faceoff_bars.png").write_bytes(b"png")
    (sub / "summary.md").write_text("# t\n\n![faceoff_bars](faceoff_bars.png)\n")
    assert _script("report").main([str(folder), "--faceoff-rounds", "2", "--num-envs", "1"]) == 0
    md = (folder / "report.md").read_text()
    assert "![faceoff_bars](radius/battle/faceoff_bars.png)" in md
    for target in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md):  # every image link resolves
        assert (folder / target).is_file(), target


def test_report_reads_run_copies_without_checkpoints(runs: dict[str, Path], tmp_path: Path) -> None:
    """results/reproduction keeps no .pt files in git: the report then reads each run's Hydra
    config and episode log (plain, or gzipped as ``scripts/reproduce.py evaluate`` copies it)."""
    import gzip

    from gamfq_trl.evaluation.report import collect_runs
    from gamfq_trl.training.checkpoint import read_checkpoint
    from gamfq_trl.training.episode_stats import read_episode_log

    folder = tmp_path / "copies"
    for name in ("gamfq", "mfq"):
        src, dst = runs[name], folder / name / "s0"
        dst.mkdir(parents=True)
        if name == "mfq":
            with gzip.open(dst / "episodes.jsonl.gz", "wb") as f:
                f.write((src / "episodes.jsonl").read_bytes())
        else:
            shutil.copy2(src / "episodes.jsonl", dst / "episodes.jsonl")
        cfg = read_checkpoint(src / "checkpoints" / "final.pt")["config"]
        (dst / ".hydra").mkdir()
        OmegaConf.save(OmegaConf.create(cfg), dst / ".hydra" / "config.yaml")
    assert not list(folder.rglob("*.pt"))
    episodes = {r["algo"]: r["episodes"] for r in collect_runs(folder)}
    assert episodes == {n: len(read_episode_log(runs[n])) for n in ("gamfq", "mfq")}
    assert _script("report").main([str(folder), "--faceoff-rounds", "0"]) == 0
    md = (folder / "report.md").read_text()
    assert "gamfq" in md and "mfq" in md and (folder / "curves_battle_team.png").is_file()


def test_render_gif(runs: dict[str, Path], tmp_path: Path) -> None:
    import imageio.v2 as imageio

    gif = tmp_path / "round.gif"
    rc = _script("render").main(
        [str(runs["gamfq"]), "scripted", "--out", str(gif), "--max-steps", "6", "--scale", "1"]
    )
    assert rc == 0 and gif.is_file()
    frames = imageio.mimread(gif)
    assert len(frames) >= 2 and frames[0].ndim == 3


def test_world_mismatch_is_reported() -> None:
    from gamfq_trl.evaluation.runs import LoadedRun, eval_env_options

    def fake(path: str, **env) -> LoadedRun:
        return LoadedRun(
            Path(path), path, "mfq", "battle", config={"env": {"task": "battle", **env}}
        )

    # defaults spelled out equal defaults left out; radius/max_steps may differ
    same = eval_env_options(
        [fake("/r1", max_steps=30), fake("/r2", map_size=28, radius=4)], "battle"
    )
    assert same == {"max_steps": 30}
    with pytest.raises(RunError, match=r"/r1 and /r2: .*map_size"):
        eval_env_options([fake("/r1"), fake("/r2", map_size=30)], "battle")
    # runs trained in different slot / action orders may meet; a random-order run makes the
    # referee random for both
    mixed = [fake("/r1", slot_order="ego"), fake("/r2", action_order="random")]
    assert eval_env_options(mixed, "battle") == {"action_order": "random"}
    assert eval_env_options([fake("/r1", action_order="group"), fake("/r2")], "battle") == {}


def test_distinct_games_counts_replayed_rounds() -> None:

    def rec(half: int, length: int, result: str) -> dict:
        return {
            "round": 0, "half": half, "side1_group": "red", "length": length,
            "reward_a": 1.0, "reward_b": 2.0, "survivors_a": 3, "survivors_b": 4,
            "outcome": "a", "side1_result": result, "side1_reward": 1.0, "side2_reward": 2.0,
            "side1_survivors": 3, "side2_survivors": 4,
        }  # fmt: skip

    records = [rec(1, 100, "win")] * 3 + [rec(1, 90, "win"), rec(2, 100, "loss")]
    res = FaceoffResult("x", "y", "gamfq", "mfq", None, None, "battle", None, 5, 0, 1, "final")
    res.records = records
    s = res.summary()
    assert (s["half1"]["distinct_games"], s["half2"]["distinct_games"]) == (2, 1)
    assert res.distinct_games() == 3
    assert "side 1 wins 4/4 as group A, 0/1 as group B; distinct games 2 and 1" in (
        res.format_summary()
    )


def test_tiebreak_counts_separate_reward_wins() -> None:
    """Wins at equal survivors (decided on reward) are counted apart from decisive wins."""

    def rec(result: str, own: int, other: int) -> dict:
        return {
            "round": 0, "half": 1, "side1_group": "red", "length": 500, "reward_a": 1.0,
            "reward_b": 0.0, "survivors_a": own, "survivors_b": other, "outcome": "a",
            "side1_result": result, "side1_reward": 1.0, "side2_reward": 0.0,
            "side1_survivors": own, "side2_survivors": other,
        }  # fmt: skip

    records = [rec("win", 25, 25)] * 3 + [rec("win", 5, 2), rec("loss", 3, 3), rec("loss", 0, 4)]
    res = FaceoffResult(
        "x", "y", "gamfq", "mfq", None, None, "battle_gathering", None, 6, 0, 1, "f"
    )
    res.records = records
    s = res.summary()
    assert (s["wins"], s["tiebreak_wins"], s["tiebreak_losses"]) == (4, 3, 1)
    assert s["decisive_wins"] == 1 and s["decisive_win_rate"] == 1 / 6
    assert (s["decisive_win_low"], s["decisive_win_high"]) == wilson_interval(1, 6)
    assert "decided on reward at equal survivors: 3 of side 1's wins, 1 of its losses" in (
        res.format_summary()
    )
    pp = FaceoffResult(
        "x", "y", "gamfq", "mfq", None, None, "predator_prey", "fraction", 6, 0, 1, "f"
    )
    pp.records = records
    assert "tiebreak_wins" not in pp.summary()  # predator-prey has no reward tie-break


def _match(run1: str, run2: str, algo1: str, algo2: str, wins: int, rounds: int = 20):
    res = FaceoffResult(run1, run2, algo1, algo2, None, None, "battle", None, rounds, 0, 1, "x")
    res.records = [
        {
            "half": 1 + (i >= rounds // 2),
            "side1_result": "win" if i < wins else "loss",
            "round": i,
            "side1_group": "red",
            "length": 10,
            "outcome": "a",
            "reward_a": 1.0,
            "reward_b": 1.0,
            "survivors_a": 1,
            "survivors_b": 1,
            "side1_reward": 1.0,
            "side2_reward": 1.0,
            "side1_survivors": 1,
            "side2_survivors": 1,
        }  # fmt: skip
        for i in range(rounds)
    ]
    return res


def _tournament(win_of: dict[str, int]) -> list[FaceoffResult]:
    """Runs g0..g2 (algo gamfq) each against b0..b2 (algo mfq), g_i winning win_of[g_i]/20."""
    return [
        _match(f"g{i}", f"b{j}", "gamfq", "mfq", win_of[f"g{i}"])
        for i in range(3)
        for j in range(3)
    ]


def test_seed_bootstrap_widens_when_seeds_disagree() -> None:
    from gamfq_trl.evaluation.tournament import rating_tables, seed_bootstrap_ratings

    alike = _tournament({"g0": 14, "g1": 14, "g2": 14})
    split = _tournament({"g0": 20, "g1": 11, "g2": 11})  # one lucky seed, the same mean (14)
    widths = {}
    for name, matches in (("alike", alike), ("split", split)):
        tables = rating_tables(matches, n_boot=100)
        rows = {r["name"]: r for r in tables["algo_seeds"]}
        pooled = {r["name"]: r for r in tables["algo"]}
        assert rows["gamfq"]["seeds"] == 3 and rows["mfq"]["seeds"] == 3
        for algo in ("gamfq", "mfq"):  # the point estimate is the pooled fit's
            assert rows[algo]["rating"] == pytest.approx(pooled[algo]["rating"], abs=1e-6)
        assert rows["gamfq"]["low"] <= rows["gamfq"]["rating"] <= rows["gamfq"]["high"]
        widths[name] = rows["gamfq"]["high"] - rows["gamfq"]["low"]
    assert widths["alike"] == pytest.approx(0.0, abs=1e-6)  # every seed the same: no spread
    assert widths["split"] > 50.0  # which seeds are drawn moves the rating
    one_seed = seed_bootstrap_ratings([_match("g0", "b0", "gamfq", "mfq", 15)], n_boot=20)
    assert all(r["low"] == pytest.approx(r["rating"]) == pytest.approx(r["high"]) for r in one_seed)
    assert "interval over training seeds" in _tournament_md(split)


def _tournament_md(matches: list[FaceoffResult]) -> str:
    from gamfq_trl.evaluation.tournament import Tournament, rating_tables

    return Tournament(
        task="battle",
        rule=None,
        entries=sorted({m.side1 for m in matches} | {m.side2 for m in matches}),
        algos={},
        matches=matches,
        ratings=rating_tables(matches, n_boot=20),
    ).to_markdown()


def test_q_gap_script_reads_a_run_and_refuses_bad_input(runs, capsys) -> None:
    q_gap = _script("q_gap")
    assert q_gap.main([str(runs["mfq"]), "--steps", "20", "--num-envs", "2"]) == 0
    out = capsys.readouterr().out
    assert "red action_value:" in out and "blue action_value:" in out
    assert q_gap.main([str(runs["mfq"]), "--steps", "0"]) == 2
    assert q_gap.main(["no/such/run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: no/such/run: no such run directory")


def test_seed_bootstrap_ignores_replicates_where_an_algorithm_has_no_games() -> None:
    from gamfq_trl.evaluation.tournament import seed_bootstrap_ratings

    # A partial round-robin: pomfq's only run played only g1. A replicate that draws g0
    # twice leaves pomfq without games; it must not rate pomfq at the table's centre.
    matches = [
        _match("g0", "b0", "gamfq", "mfq", 10),
        _match("g1", "b0", "gamfq", "mfq", 10),
        _match("p0", "g1", "pomfq", "gamfq", 20),
    ]
    rows = {r["name"]: r for r in seed_bootstrap_ratings(matches, n_boot=200)}
    pomfq = rows["pomfq"]
    assert 100 < pomfq["replicates"] < 200  # about 3/4 of the replicates draw g1
    assert rows["gamfq"]["replicates"] == rows["mfq"]["replicates"] == 200
    assert pomfq["rating"] > 1200
    # Every replicate that rates pomfq draws p0 and g1 with the same results: no spread.
    assert pomfq["low"] == pytest.approx(pomfq["rating"], abs=60.0)
    assert pomfq["low"] <= pomfq["rating"] <= pomfq["high"]
    # An algorithm without rounds against another algorithm gets no row.
    alone = [*matches, _match("i0", "i1", "iql", "iql", 10)]
    assert "iql" not in {r["name"] for r in seed_bootstrap_ratings(alone, n_boot=20)}


def test_each_side_observes_with_its_own_slot_order():
    """A run trained with ``env.slot_order=ego`` keeps it in a face-off against one trained
    before the option existed (column order); fixed opponents leave the env's order."""
    from pathlib import Path

    from gamfq_trl.envs import make_env
    from gamfq_trl.evaluation.faceoff import _side_slot_order, apply_group_slot_order
    from gamfq_trl.evaluation.runs import LoadedRun

    ego = LoadedRun(Path("a"), "a", "gamfq", "battle", config={"env": {"slot_order": "ego"}})
    old = LoadedRun(Path("b"), "b", "mfq", "battle", config={"env": {}})
    fixed = LoadedRun(None, "scripted", "scripted", None)
    assert [_side_slot_order(s) for s in (ego, old, fixed)] == ["ego", "column", None]
    env = make_env("battle", num_envs=1, seed=0)
    apply_group_slot_order(env, {"red": _side_slot_order(fixed), "blue": _side_slot_order(ego)})
    assert env.slot_order == {"red": "column", "blue": "ego"}
    apply_group_slot_order(env, {"red": _side_slot_order(ego), "blue": _side_slot_order(old)})
    assert env.slot_order == {"red": "ego", "blue": "column"}
