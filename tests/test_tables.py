"""Wrench tables: round trip, and every bad input named by file, column and row."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from corl_warp.errors import InputError
from corl_warp.io.tables import (REQUIRED_COLUMNS, VELOCITY_COLUMNS, WRENCH_COLUMNS, read_wrench_table,
                                 validate_wrench_table, write_wrench_table)

HEADER = ",".join(REQUIRED_COLUMNS)


def _table(n=5, seed=0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    df = pd.DataFrame(rng.normal(size=(n, 12)), columns=list(REQUIRED_COLUMNS))
    df[["p", "q", "r"]] = 0.0
    df["kind"] = "linear"
    df["case"] = [f"c{i}" for i in range(n)]
    df["note"] = np.arange(n) * 1.5
    return df


def _csv(tmp_path, lines, name="t.csv"):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def test_constants():
    assert VELOCITY_COLUMNS == ("u", "v", "w", "p", "q", "r")
    assert WRENCH_COLUMNS == ("Fx", "Fy", "Fz", "Mx", "My", "Mz")


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_round_trip_exact(tmp_path, suffix):
    df = _table()
    path = write_wrench_table(df, tmp_path / f"w{suffix}")
    back = read_wrench_table(path)
    for c in REQUIRED_COLUMNS:
        assert back[c].dtype == np.float64
        np.testing.assert_array_equal(back[c].to_numpy(), df[c].to_numpy())  # full precision
    assert list(back["kind"]) == ["linear"] * 5
    assert list(back["case"]) == list(df["case"])
    np.testing.assert_array_equal(back["note"].to_numpy(dtype=float), df["note"].to_numpy())  # extra kept
    assert [p.name for p in tmp_path.iterdir()] == [f"w{suffix}"]  # no temp file left behind


def test_kind_optional_and_columns_any_order(tmp_path):
    cols = list(reversed(REQUIRED_COLUMNS))
    p = _csv(tmp_path, [",".join(cols), ",".join(str(float(i)) for i in range(12))])
    df = read_wrench_table(p)
    assert df["u"].iloc[0] == 11.0 and df["Mz"].iloc[0] == 0.0
    assert "kind" not in df.columns


def test_missing_column(tmp_path):
    cols = [c for c in REQUIRED_COLUMNS if c != "My"]
    p = _csv(tmp_path, [",".join(cols), ",".join(["0"] * 11)])
    with pytest.raises(InputError, match=r"t\.csv.*missing required column.*'My'"):
        read_wrench_table(p)


def test_missing_column_case_hint(tmp_path):
    cols = ["U" if c == "u" else c for c in REQUIRED_COLUMNS]
    p = _csv(tmp_path, [",".join(cols), ",".join(["0"] * 12)])
    with pytest.raises(InputError, match=r"'u' \(found 'U'"):
        read_wrench_table(p)


def test_duplicate_header(tmp_path):
    p = _csv(tmp_path, [HEADER + ",Fx", ",".join(["0"] * 13)])
    with pytest.raises(InputError, match=r"t\.csv.*duplicate column.*'Fx'"):
        read_wrench_table(p)


def test_duplicate_header_parquet(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = [pa.array([0.0])] * 13
    pq.write_table(pa.Table.from_arrays(arrays, names=list(REQUIRED_COLUMNS) + ["u"]), tmp_path / "d.parquet")
    with pytest.raises(InputError, match=r"d\.parquet.*duplicate column.*'u'"):
        read_wrench_table(tmp_path / "d.parquet")


@pytest.mark.parametrize("bad, what", [("abc", "'abc', which is not a number"), ("nan", "nan"),
                                       ("inf", "inf"), ("-inf", "-inf"), ("", "an empty value")])
def test_bad_value_names_column_and_row(tmp_path, bad, what):
    good = ",".join(["0"] * 12)
    vals = ["0"] * 12
    vals[REQUIRED_COLUMNS.index("Fy")] = bad
    p = _csv(tmp_path, [HEADER, good, good, ",".join(vals), good])
    with pytest.raises(InputError) as e:
        read_wrench_table(p)
    msg = str(e.value)
    assert "t.csv" in msg and "column 'Fy'" in msg and "data row 3 (line 4)" in msg and what in msg


def test_blank_line_keeps_line_numbers(tmp_path):
    good = ",".join(["0"] * 12)
    bad = ",".join(["0"] * 11 + ["x"])
    p = _csv(tmp_path, [HEADER, good, "", bad])
    with pytest.raises(InputError, match=r"column 'Mz', data row 3 \(line 4\)"):
        read_wrench_table(p)
    p = _csv(tmp_path, [HEADER, good, "", good], name="ok.csv")
    assert len(read_wrench_table(p)) == 2


def test_bad_value_parquet_row(tmp_path):
    df = _table()
    df.loc[3, "w"] = np.inf
    df.to_parquet(tmp_path / "b.parquet")
    with pytest.raises(InputError, match=r"b\.parquet: column 'w', row 4: inf"):
        read_wrench_table(tmp_path / "b.parquet")
    df = _table().astype({"Mx": object})
    df.loc[1, "Mx"] = "oops"
    df["Mx"] = df["Mx"].astype(str)
    df.to_parquet(tmp_path / "s.parquet")
    with pytest.raises(InputError, match=r"s\.parquet: column 'Mx', row 2: 'oops'"):
        read_wrench_table(tmp_path / "s.parquet")


def test_inconsistent_kind(tmp_path):
    df = _table()
    df.loc[2, "q"] = 0.3  # a "linear" row that rotates
    df.to_parquet(tmp_path / "k.parquet")
    with pytest.raises(InputError, match=r"k\.parquet: row 3: kind 'linear' requires p=q=r=0, got q=0.3"):
        read_wrench_table(tmp_path / "k.parquet")
    df = _table()
    df[["u", "v", "w"]] = 0.0
    df[["p", "q", "r"]] = 1.0
    df["kind"] = "angular"
    df.loc[4, "v"] = -0.2
    with pytest.raises(InputError, match=r"row 5: kind 'angular' requires u=v=w=0, got v=-0.2"):
        validate_wrench_table(df)
    df.loc[4, "kind"] = "coupled"
    assert validate_wrench_table(df)["kind"].iloc[4] == "coupled"


def test_kind_csv_row_and_unknown_kind(tmp_path):
    lin = ",".join(["0"] * 12) + ",linear"
    rot = ",".join(["0"] * 5 + ["1"] + ["0"] * 6) + ",linear"
    p = _csv(tmp_path, [HEADER + ",kind", lin, rot])
    with pytest.raises(InputError, match=r"t\.csv: data row 2 \(line 3\): kind 'linear' requires p=q=r=0, got r=1"):
        read_wrench_table(p)
    p = _csv(tmp_path, [HEADER + ",kind", lin, ",".join(["0"] * 12) + ",sideways"], name="u.csv")
    with pytest.raises(InputError, match=r"u\.csv: column 'kind', data row 2 \(line 3\): 'sideways' is not one of"):
        read_wrench_table(p)


def test_empty_table(tmp_path):
    with pytest.raises(InputError, match=r"e\.csv: the table has no data rows"):
        read_wrench_table(_csv(tmp_path, [HEADER], name="e.csv"))
    (tmp_path / "z.csv").write_text("")
    with pytest.raises(InputError, match=r"z\.csv: empty file"):
        read_wrench_table(tmp_path / "z.csv")
    _table().iloc[:0].to_parquet(tmp_path / "e.parquet")
    with pytest.raises(InputError, match=r"e\.parquet: the table has no data rows"):
        read_wrench_table(tmp_path / "e.parquet")


def test_missing_file_and_bad_suffix(tmp_path):
    with pytest.raises(InputError, match=r"nope\.csv' does not exist"):
        read_wrench_table(tmp_path / "nope.csv")
    with pytest.raises(InputError, match=r"t\.xlsx: unknown table format"):
        read_wrench_table(tmp_path / "t.xlsx")
    with pytest.raises(InputError, match=r"unknown table format"):
        write_wrench_table(_table(), tmp_path / "t.txt")


def test_write_refuses_bad_frame_and_leaves_nothing(tmp_path):
    df = _table().drop(columns=["Fz"])
    with pytest.raises(InputError, match="'Fz'"):
        write_wrench_table(df, tmp_path / "w.csv")
    assert list(tmp_path.iterdir()) == []
