"""Reading a run's episode log: plain ``episodes.jsonl`` (what training writes) or the
gzipped ``episodes.jsonl.gz`` kept in git, a truncated last line, and no log at all."""

from __future__ import annotations

import gzip
import json

import pytest
from conftest import load_script

from gamfq_trl.training.episode_stats import (
    episode_log_path,
    find_episode_log,
    read_episode_lines,
    read_episode_log,
)

RECORDS = [{"episode": e, "length": 10 + e, "red/reward": 0.5 * e} for e in (1, 2, 3)]


def _text(records) -> str:
    return "".join(json.dumps(r) + "\n" for r in records)


def _gz(path, text: str) -> None:
    with gzip.GzipFile(path, "wb", mtime=0) as f:
        f.write(text.encode())


def test_plain_log_file_and_run_dir(tmp_path):
    (tmp_path / "episodes.jsonl").write_text(_text(RECORDS))
    assert read_episode_log(tmp_path / "episodes.jsonl") == RECORDS
    assert read_episode_log(tmp_path) == RECORDS
    assert episode_log_path(tmp_path) == tmp_path / "episodes.jsonl"


def test_gz_log_file_and_run_dir_with_only_the_gz(tmp_path):
    _gz(tmp_path / "episodes.jsonl.gz", _text(RECORDS))
    assert read_episode_log(tmp_path / "episodes.jsonl.gz") == RECORDS
    assert read_episode_log(tmp_path) == RECORDS
    # callers that name the plain file find the .gz beside it
    assert read_episode_log(tmp_path / "episodes.jsonl") == RECORDS
    assert find_episode_log(tmp_path) == tmp_path / "episodes.jsonl.gz"


def test_plain_log_wins_over_gz_in_a_run_dir(tmp_path):
    (tmp_path / "episodes.jsonl").write_text(_text(RECORDS[:1]))
    _gz(tmp_path / "episodes.jsonl.gz", _text(RECORDS))
    assert read_episode_log(tmp_path) == RECORDS[:1]


def test_repeated_episodes_keep_the_later_line(tmp_path):
    again = {**RECORDS[1], "red/reward": 9.0}
    (tmp_path / "episodes.jsonl").write_text(_text([*RECORDS, again]) + "\n")
    assert read_episode_log(tmp_path) == [RECORDS[0], again, RECORDS[2]]
    assert len(read_episode_lines(tmp_path)) == 4


@pytest.mark.parametrize("gz", [False, True])
def test_truncated_last_line_is_skipped(tmp_path, gz):
    text = _text(RECORDS) + json.dumps({"episode": 4, "length": 14})[:12]  # killed mid-write
    if gz:
        _gz(tmp_path / "episodes.jsonl.gz", text)
    else:
        (tmp_path / "episodes.jsonl").write_text(text)
    assert read_episode_log(tmp_path) == RECORDS


def test_a_bad_line_before_the_last_is_an_error(tmp_path):
    lines = _text(RECORDS).splitlines()
    lines.insert(1, '{"episode": ')
    (tmp_path / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"episodes\.jsonl:2: not a JSON line"):
        read_episode_log(tmp_path)


def test_no_log_names_both_paths(tmp_path):
    for path in (tmp_path, tmp_path / "episodes.jsonl", tmp_path / "episodes.jsonl.gz"):
        assert find_episode_log(path) is None
        with pytest.raises(FileNotFoundError) as err:
            read_episode_log(path)
        msg = str(err.value)
        assert "\n" not in msg
        assert str(tmp_path / "episodes.jsonl") in msg
        assert str(tmp_path / "episodes.jsonl.gz") in msg


def test_gate_report_keep_fraction_curve_reads_a_gz_log(tmp_path):
    recs = [{"episode": e, "length": 10, "red/keep_fraction": 0.2 * e} for e in (1, 2)]
    _gz(tmp_path / "episodes.jsonl.gz", _text(recs))
    curve = load_script("gate_report").keep_fraction_curve(tmp_path, bin_size=2)
    assert len(curve) == 1 and abs(curve[0]["keep"] - 0.3) < 1e-9
