"""The run's CSV logs, exactly: written, appended, counted, truncated and read back (the resume
path relies on every one of these), and the tracker's state round trip."""

from __future__ import annotations

import math

import pytest

from hopper_rl.train.metrics import (
    EPISODE_FIELDS,
    EVAL_FIELDS,
    CsvLog,
    csv_row_count,
    read_episode_rows,
    read_eval_rows,
    truncate_csv,
)

EPISODES = [
    {"episode": 1, "frames": 7, "seconds": 0.5, "steps": 7, "return": -0.15, "success": 1, "epsilon": 1.0,
     "loss": math.nan, "qtarget": 3.0, "_trajectory": [(0, 0)]},  # a key not in the fields is ignored
    {"episode": 2, "frames": 1000, "seconds": 1.25, "steps": 993, "return": -5.0, "success": 0, "epsilon": 0.5,
     "loss": 0.25, "qtarget": -2.5e-07},
]


def test_episode_log_round_trip_and_append(tmp_path):
    path = tmp_path / "episodes.csv"
    log = CsvLog(path, EPISODE_FIELDS)
    log.write(EPISODES[:1])
    assert path.read_text().splitlines()[0] == ",".join(EPISODE_FIELDS)  # flushed: readable mid-run
    assert csv_row_count(path) == 1
    log.close()
    again = CsvLog(path, EPISODE_FIELDS, append=True)  # a resumed run: no second header
    again.write(EPISODES[1:])
    again.close()
    lines = path.read_text().splitlines()
    assert len(lines) == 3 and sum(line.startswith("episode,") for line in lines) == 1
    rows = read_episode_rows(path)
    assert rows[0]["loss"] != rows[0]["loss"]  # NaN comes back as NaN
    assert [{k: v for k, v in r.items() if k != "loss"} for r in rows] == [
        {k: v for k, v in e.items() if k not in ("loss", "_trajectory")} for e in EPISODES]
    assert [type(rows[1][k]) for k in ("episode", "frames", "seconds", "epsilon", "qtarget")] == [
        int, int, float, float, float]
    assert rows[1]["loss"] == 0.25


def test_fresh_log_replaces_an_old_file(tmp_path):
    path = tmp_path / "episodes.csv"
    path.write_text("old,content\n1,2\n")
    CsvLog(path, EPISODE_FIELDS, append=False).close()
    assert path.read_text().splitlines() == [",".join(EPISODE_FIELDS)]
    path.write_text("old,content\n1,2\n")
    CsvLog(path, EPISODE_FIELDS).close()  # the default is a fresh log, not an append
    assert path.read_text().splitlines() == [",".join(EPISODE_FIELDS)]
    CsvLog(tmp_path / "new.csv", EPISODE_FIELDS, append=True).close()  # append to nothing: a header
    assert (tmp_path / "new.csv").read_text().splitlines() == [",".join(EPISODE_FIELDS)]


def _eval_rows() -> list[dict]:
    return [{"episode": 3, "frames": 400, "seconds": 2.0, "reached": 0, "energy": "", "steps": 2,
             "discounted_return": -0.1, "energy_gap": "", "value_change": math.inf, "path": "[[0, 0], [1, 0], [0, 0]]"},
            {"episode": 9, "frames": 800, "seconds": 4.0, "reached": 1, "energy": 0.15, "steps": 3,
             "discounted_return": 2.4375, "energy_gap": 0.0, "value_change": 0.0,
             "path": "[[0, 0], [1, 0], [2, 0], [2, 1]]"}]


def test_eval_log_round_trip_with_quoted_paths(tmp_path):
    path = tmp_path / "evals.csv"
    log = CsvLog(path, EVAL_FIELDS)
    log.write(_eval_rows())
    log.close()
    assert csv_row_count(path) == 2  # the paths hold commas inside quotes
    first, second = read_eval_rows(path)
    assert first["path"] == [(0, 0), (1, 0), (0, 0)] and first["reached"] is False
    assert first["energy"] is None and first["energy_gap"] is None and first["value_change"] == math.inf
    assert second["path"] == [(0, 0), (1, 0), (2, 0), (2, 1)] and second["reached"] is True
    assert (second["episode"], second["energy"], second["steps"], second["energy_gap"]) == (9, 0.15, 3, 0.0)
    assert type(second["energy_gap"]) is float and type(second["steps"]) is int


@pytest.mark.parametrize("keep", [0, 1, 2])
def test_truncate_keeps_header_and_first_rows(tmp_path, keep):
    path = tmp_path / "evals.csv"
    log = CsvLog(path, EVAL_FIELDS)
    log.write(_eval_rows())
    log.close()
    truncate_csv(path, keep)
    assert csv_row_count(path) == keep
    assert [r["episode"] for r in read_eval_rows(path)] == [3, 9][:keep]
    assert path.read_text().splitlines()[0] == ",".join(EVAL_FIELDS)
    assert [p.name for p in tmp_path.iterdir()] == ["evals.csv"]  # no temporary file left


def test_truncate_refuses_to_invent_rows(tmp_path):
    path = tmp_path / "evals.csv"
    CsvLog(path, EVAL_FIELDS).close()
    before = path.read_text()
    with pytest.raises(ValueError, match=r"evals.csv has 0 rows, the checkpoint counted 1$"):
        truncate_csv(path, 1)
    assert path.read_text() == before
    log = CsvLog(path, EVAL_FIELDS, append=True)
    log.write(_eval_rows()[:1])
    log.close()
    with pytest.raises(ValueError, match=r"evals.csv has 1 rows, the checkpoint counted 2$"):
        truncate_csv(path, 2)


def test_numbers_read_back_as_written(tmp_path):
    path = tmp_path / "n.csv"
    path.write_text("a,b,c,d,e,f,g\n3,3.0,1e3,-2,,2.5,1E2\n")
    (row,) = read_episode_rows(path)
    assert row == {"a": 3, "b": 3.0, "c": 1000.0, "d": -2, "e": None, "f": 2.5, "g": 100.0}
    assert [type(row[k]) for k in "abcdfg"] == [int, float, float, int, float, float]


