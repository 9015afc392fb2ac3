"""Trajectory logs: every bad log is refused with the file, row and column; round trips; atomic writes."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from corl_warp.errors import InputError
from corl_warp.io.logs import STATE_COLUMNS, command_columns, read_log, split_trials, write_log

N_ROWS = 12
ROUND_TRIP_TOL = 1e-12  # quaternions are renormalised on read: last-bit changes only


def good_log(n: int = N_ROWS, trials: tuple[str, ...] = ("a", "b")) -> pd.DataFrame:
    """A valid log: ``len(trials)`` trials of ``n // len(trials)`` rows at 50 Hz, level, slow surge."""
    rng = np.random.default_rng(0)
    per = n // len(trials)
    t = np.tile(np.arange(per) * 0.02, len(trials))
    df = pd.DataFrame({"trial": np.repeat(list(trials), per), "t": t})
    for c in STATE_COLUMNS[1:]:
        df[c] = rng.normal(0.0, 0.1, len(df))
    q = rng.normal(size=(len(df), 4))
    df[["qx", "qy", "qz", "qw"]] = q / np.linalg.norm(q, axis=1, keepdims=True)
    for k in range(6):
        df[f"cmd{k}"] = rng.uniform(-1, 1, len(df))
    df["note"] = "extra"
    return df


def write_csv(df: pd.DataFrame, path) -> None:
    """Write without validation (bad logs must reach the reader)."""
    df.to_csv(path, index=False)


def assert_names(err: pytest.ExceptionInfo, path, row: int, column: str) -> None:
    msg = str(err.value)
    assert str(path) in msg, msg
    assert re.search(rf"\brow {row}\b", msg), msg
    assert column in msg, msg


@pytest.mark.parametrize("case, row, column", [
    ("gap", 5, "'t'"),
    ("non_monotonic", 4, "'t'"),
    ("repeated_time", 3, "'t'"),
    ("nan", 7, "'v'"),
    ("inf", 2, "'r'"),
    ("empty_cell", 8, "'x'"),
    ("non_numeric", 6, "'q'"),
    ("cmd_high", 3, "'cmd2'"),
    ("cmd_low", 10, "'cmd5'"),
    ("non_unit_quat", 9, "qx, qy, qz, qw"),
    ("non_contiguous_trial", 11, "'trial'"),
])
def test_bad_log_names_row_and_column(tmp_path, case, row, column):
    df = good_log()
    i = row - 1  # data row -> index
    df = df.astype({"x": object, "q": object}) if case in ("empty_cell", "non_numeric") else df
    if case == "gap":
        df.loc[i:5, "t"] += 2.0  # rows 5..6 of trial 'a' jump by 2 s
    elif case == "non_monotonic":
        df.loc[i, "t"] = df.loc[i - 1, "t"] - 0.01
    elif case == "repeated_time":
        df.loc[i, "t"] = df.loc[i - 1, "t"]
    elif case == "nan":
        df.loc[i, "v"] = np.nan
    elif case == "inf":
        df.loc[i, "r"] = np.inf
    elif case == "empty_cell":
        df.loc[i, "x"] = ""
    elif case == "non_numeric":
        df.loc[i, "q"] = "fast"
    elif case == "cmd_high":
        df.loc[i, "cmd2"] = 1.2
    elif case == "cmd_low":
        df.loc[i, "cmd5"] = -1.01
    elif case == "non_unit_quat":
        df.loc[i, ["qx", "qy", "qz", "qw"]] *= 1.01
    elif case == "non_contiguous_trial":
        df.loc[i:, "trial"] = "a"  # trial 'a' again after 'b'
        df.loc[i:, "t"] = [10.0, 10.02]
    path = tmp_path / f"{case}.csv"
    write_csv(df, path)
    with pytest.raises(InputError) as err:
        read_log(path)
    assert_names(err, path, row, column)


def test_missing_column(tmp_path):
    path = tmp_path / "missing.csv"
    write_csv(good_log().drop(columns=["qw"]), path)
    with pytest.raises(InputError, match=r"missing column 'qw'") as err:
        read_log(path)
    assert str(path) in str(err.value)


def test_command_columns_contiguous(tmp_path):
    path = tmp_path / "cmd_gap.parquet"
    good_log().drop(columns=["cmd3"]).to_parquet(path)
    with pytest.raises(InputError, match=r"missing column 'cmd3'"):
        read_log(path)
    path = tmp_path / "no_cmd.csv"
    write_csv(good_log().drop(columns=[f"cmd{k}" for k in range(6)]), path)
    with pytest.raises(InputError, match=r"missing column 'cmd0'"):
        read_log(path)


def test_gap_limit_is_a_parameter(tmp_path):
    df = good_log()
    df.loc[4:5, "t"] += 2.0
    path = tmp_path / "gap.csv"
    write_csv(df, path)
    assert len(read_log(path, max_gap=3.0)) == N_ROWS


def test_quaternion_renormalised_commands_clipped(tmp_path):
    df = good_log()
    df.loc[0, ["qx", "qy", "qz", "qw"]] *= 1.0005  # within tolerance
    df.loc[1, "cmd0"] = 1.0 + 5e-7
    path = tmp_path / "ok.csv"
    write_csv(df, path)
    out = read_log(path)
    assert np.allclose(np.linalg.norm(out[["qx", "qy", "qz", "qw"]].to_numpy(), axis=1), 1.0, atol=1e-14)
    assert out["cmd0"].max() <= 1.0


def test_missing_trial_is_one_trial_and_extras_kept(tmp_path):
    df = good_log(trials=("x",)).drop(columns=["trial"])
    path = tmp_path / "single.parquet"
    df.to_parquet(path)
    out = read_log(path)
    assert (out["trial"] == "0").all() and "note" in out.columns
    assert len(split_trials(out)) == 1
    assert command_columns(out) == [f"cmd{k}" for k in range(6)]


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_round_trip(tmp_path, suffix):
    df = good_log(trials=("1", "2", "3"))
    path = write_log(df, tmp_path / f"log{suffix}")
    out = read_log(path)
    assert list(out["trial"]) == list(df["trial"])
    cols = list(STATE_COLUMNS) + command_columns(df)
    np.testing.assert_allclose(out[cols].to_numpy(), df[cols].to_numpy(), rtol=0, atol=ROUND_TRIP_TOL)
    parts = split_trials(out)
    assert [p["trial"].iloc[0] for p in parts] == ["1", "2", "3"]
    assert [p.index[0] for p in parts] == [0, 4, 8]  # index + 1 = the file's row


def test_write_refuses_bad_log(tmp_path):
    df = good_log()
    df.loc[3, "u"] = np.nan
    with pytest.raises(InputError, match=r"row 4, column 'u'"):
        write_log(df, tmp_path / "bad.csv")
    assert list(tmp_path.iterdir()) == []


def test_failed_write_leaves_no_file(tmp_path, monkeypatch):
    target = tmp_path / "log.parquet"

    def broken(self, path, *a, **k):
        with open(path, "wb") as f:
            f.write(b"PAR1 half a file")
        raise OSError("disk full")

    monkeypatch.setattr(pd.DataFrame, "to_parquet", broken)
    with pytest.raises(OSError, match="disk full"):
        write_log(good_log(), target)
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_previous_file(tmp_path, monkeypatch):
    target = tmp_path / "log.csv"
    write_log(good_log(), target)
    before = target.read_bytes()

    def broken(self, path, *a, **k):
        with open(path, "w") as f:
            f.write("t,x\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(pd.DataFrame, "to_csv", broken)
    with pytest.raises(KeyboardInterrupt):
        write_log(good_log(), target)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["log.csv"]
