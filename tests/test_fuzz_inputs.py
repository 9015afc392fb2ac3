"""Property-based fuzzing of the input boundary (docs/inputs.md), with Hypothesis.

Random corruptions of valid wrench tables, trajectory logs, command files, model files, vehicle USD
and SDM files (truncation, NaN/inf/huge values, dropped or duplicated columns and rows, wrong types,
separators and encodings, random bytes) must give either a correct result or an ``InputError``
naming the file; never another exception, a NaN in an output, a partial file or a changed input.

"Correct" is checked against an independent reading of the same bytes: the stdlib ``csv`` module
and ``float()`` for tables, logs and command files, ``tomllib`` for model files, a regular
expression over the USD text for the vehicle's figures.

The default run is small and deterministic (``derandomize``); ``pytest -m slow`` runs the same
properties on many more random examples.
"""

from __future__ import annotations

import csv
import hashlib
import io
import re
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from corl_warp.assets import EXAMPLE_LOGS, REFERENCE_SDM, REFERENCE_VEHICLE
from corl_warp.errors import InputError
from corl_warp.io.validate import PARAM_LIMIT

QUICK = dict(deadline=None, database=None, derandomize=True, suppress_health_check=list(HealthCheck))
LONG = dict(deadline=None, database=None, suppress_health_check=list(HealthCheck))

TABLE_COLUMNS = ["u", "v", "w", "p", "q", "r", "Fx", "Fy", "Fz", "Mx", "My", "Mz"]
LOG_NUMERIC = ["t", "x", "y", "z", "qx", "qy", "qz", "qw", "u", "v", "w", "p", "q", "r"] + [f"cmd{k}" for k in range(6)]

#: cell values a corruption writes: not numbers, not finite, beyond float32, fractions, odd spellings
CELLS = ["nan", "NaN", "inf", "-inf", "Infinity", "1e39", "-1e39", "1e300", "3.5e38", "1e13", "", " ", "abc",
         "1,5", "0x1A", "True", "1e-400", "\u0663", "\u22121", "+1", "1_000", "9" * 400, "None", "null", "2.5",
         "-0", "1e3", "1001", "'1'", '"1"']


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def names_file(err: InputError, path: Path) -> bool:
    return str(path) in str(err) or path.name in str(err)


# -- corruptions of delimited text ----------------------------------------------------------------
@st.composite
def corrupted_csv(draw, text: str) -> bytes:
    """``text`` (a CSV without quotes) after 1 to 3 random corruptions, as bytes."""
    lines = text.rstrip("\n").split("\n")
    rows = [ln.split(",") for ln in lines]
    encoding = "utf-8"
    tail = b""
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["cell", "cell", "cell", "float", "drop_col", "dup_col", "drop_row", "dup_row",
                                   "swap_rows", "header", "sep", "blank", "quote", "encoding", "bytes",
                                   "truncate", "short_row", "long_row", "long_rows"]))
        if not rows or not rows[0]:
            break
        n_rows, n_cols = len(rows), max(len(r) for r in rows)
        r = draw(st.integers(0, n_rows - 1))
        c = draw(st.integers(0, n_cols - 1))
        if op == "cell" and c < len(rows[r]):
            rows[r][c] = draw(st.sampled_from(CELLS))
        elif op == "float" and r > 0 and c < len(rows[r]):
            rows[r][c] = repr(draw(st.floats(allow_nan=True, allow_infinity=True, width=64)))
        elif op == "drop_col":
            rows = [row[:c] + row[c + 1:] for row in rows]
        elif op == "dup_col":
            rows = [row[:c + 1] + row[c:c + 1] + row[c + 1:] for row in rows]
        elif op == "drop_row" and n_rows > 1:
            rows.pop(draw(st.integers(1, n_rows - 1)))
        elif op == "dup_row":
            rows.insert(r, list(rows[r]))
        elif op == "swap_rows" and n_rows > 2:
            a, b = draw(st.integers(1, n_rows - 1)), draw(st.integers(1, n_rows - 1))
            rows[a], rows[b] = rows[b], rows[a]
        elif op == "header" and c < len(rows[0]):
            rows[0][c] = draw(st.sampled_from([rows[0][c].upper(), rows[0][c] + " ", "", "x", rows[0][-1]]))
        elif op == "sep":
            sep = draw(st.sampled_from([";", "\t", " ", "|"]))
            rows = [[sep.join(row)] for row in rows] if draw(st.booleans()) else (
                rows[:r] + [[sep.join(rows[r])]] + rows[r + 1:])
        elif op == "blank":
            rows.insert(r + 1, [draw(st.sampled_from(["", "   ", ",,,"]))])
        elif op == "quote" and c < len(rows[r]):
            rows[r][c] = f'"{rows[r][c]}"'
        elif op == "encoding":
            encoding = draw(st.sampled_from(["utf-16", "utf-8-sig", "latin-1+", "utf-8+bad"]))
        elif op == "bytes":
            tail = draw(st.binary(min_size=1, max_size=40))
        elif op == "truncate":
            keep = draw(st.integers(0, max(0, len(rows) - 1)))
            rows = rows[:keep] + ([rows[keep][:c]] if keep < len(rows) else [])
        elif op == "short_row" and r > 0:
            rows[r] = rows[r][:-1]
        elif op == "long_row" and r > 0:
            rows[r] = rows[r] + ["1"]
        elif op == "long_rows":  # every data row one field longer (pandas took the first as an index)
            rows = rows[:1] + [row + [draw(st.sampled_from(["", "1"]))] for row in rows[1:]]
    out = "\n".join(",".join(row) for row in rows) + "\n"
    if encoding == "latin-1+":
        data = ("\u00e9" + out).encode("latin-1", errors="replace")
    elif encoding == "utf-8+bad":
        data = out.encode() + b"\xff\xfe\x80"
    else:
        data = out.encode(encoding)
    if tail:
        pos = draw(st.integers(0, len(data)))
        data = data[:pos] + tail + data[pos:]
    return data


def reference_rows(data: bytes) -> tuple[list[str], list[list[str]]]:
    """Header and data rows read by the stdlib (the independent reading of an accepted file)."""
    text = data.decode("utf-8-sig")
    rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
    return [h.strip() for h in rows[0]], rows[1:]


def reference_column(header, rows, name) -> np.ndarray:
    k = header.index(name)
    return np.array([float(r[k].strip()) for r in rows])


# -- wrench tables -----------------------------------------------------------------------------------
def _table_text() -> str:
    rng = np.random.default_rng(7)
    df = pd.DataFrame(np.round(rng.uniform(-2, 2, (12, 12)), 6), columns=TABLE_COLUMNS)
    df["case"] = [f"c{i}" for i in range(12)]
    return df.to_csv(index=False)


TABLE_TEXT = _table_text()


def check_table(data: bytes, suffix: str = ".csv") -> None:
    from corl_warp.io.tables import LIMITS, read_wrench_table

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"table{suffix}"
        path.write_bytes(data)
        before = sha(path)
        try:
            df = read_wrench_table(path)
        except InputError as e:
            assert names_file(e, path), e
        else:
            values = df[TABLE_COLUMNS].to_numpy(np.float64)
            assert np.isfinite(values).all()
            assert all((df[c].abs() <= LIMITS[c]).all() for c in TABLE_COLUMNS)
            if suffix == ".csv":  # the same numbers as the stdlib reads
                header, rows = reference_rows(data)
                assert len(rows) == len(df)
                for c in TABLE_COLUMNS:
                    np.testing.assert_allclose(df[c].to_numpy(), reference_column(header, rows, c), rtol=1e-15)
        assert sha(path) == before


@given(st.data())
@settings(max_examples=60, **QUICK)
def test_fuzz_wrench_table_csv(data):
    check_table(data.draw(corrupted_csv(TABLE_TEXT)))


@pytest.mark.slow
@given(st.data())
@settings(max_examples=2000, **LONG)
def test_fuzz_wrench_table_csv_long(data):
    check_table(data.draw(corrupted_csv(TABLE_TEXT)))


@st.composite
def corrupted_frame(draw, df: pd.DataFrame) -> pd.DataFrame:
    """``df`` after a corruption of its values or types (for Parquet)."""
    df = df.copy()
    op = draw(st.sampled_from(["value", "value", "text", "bool", "drop", "int", "object", "empty"]))
    col = draw(st.sampled_from(list(df.columns)))
    if op in ("bool", "int"):
        col = draw(st.sampled_from([c for c in df.columns if pd.api.types.is_float_dtype(df[c])]))
    i = draw(st.integers(0, len(df) - 1))
    if op == "value":
        df[col] = df[col].astype(object)
        df.loc[i, col] = draw(st.sampled_from([np.nan, np.inf, -np.inf, 1e39, 1e300, -3e38, 1e13, None]))
    elif op == "text":
        df[col] = df[col].astype(str)
        df.loc[i, col] = draw(st.sampled_from(CELLS))
    elif op == "bool":
        df[col] = df[col] > 0
    elif op == "drop":
        df = df.drop(columns=col)
    elif op == "int":
        df[col] = df[col].round().astype(np.int64)
    elif op == "object":
        df[col] = df[col].astype(object)
    elif op == "empty":
        df = df.iloc[:0]
    return df


def parquet_bytes(df: pd.DataFrame) -> bytes:
    """``df`` as Parquet; an example pyarrow cannot write (a column of mixed types) is skipped."""
    buf = io.BytesIO()
    try:
        df.to_parquet(buf, index=False)
    except Exception:  # noqa: BLE001 - pyarrow's many conversion errors: not a file a user could have
        assume(False)
    return buf.getvalue()


@given(st.data())
@settings(max_examples=25, **QUICK)
def test_fuzz_wrench_table_parquet(data):
    df = pd.read_csv(io.StringIO(TABLE_TEXT))
    bad = data.draw(corrupted_frame(df))
    raw = parquet_bytes(bad)
    if data.draw(st.booleans()):  # and byte damage
        cut = data.draw(st.integers(0, len(raw)))
        raw = raw[:cut] + data.draw(st.binary(max_size=16))
    check_table(raw, ".parquet")


# -- trajectory logs ---------------------------------------------------------------------------------
LOG_TEXT = "\n".join(EXAMPLE_LOGS[0].read_text().splitlines()[:31]) + "\n"


def check_log(data: bytes) -> None:
    from corl_warp.io.logs import LIMITS, command_columns, read_log

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "log.csv"
        path.write_bytes(data)
        before = sha(path)
        try:
            df = read_log(path)
        except InputError as e:
            assert names_file(e, path), e
        else:
            header, rows = reference_rows(data)
            cmds = command_columns(df)  # as many thrusters as the header names, cmd0 upwards
            assert cmds == [f"cmd{k}" for k in range(len(cmds))] and set(cmds) <= set(header)
            numeric = LOG_NUMERIC[:14] + cmds
            values = df[numeric].to_numpy(np.float64)
            assert np.isfinite(values).all()
            assert all((df[c].abs() <= lim).all() for c, lim in LIMITS.items())
            assert len(rows) == len(df)
            ref = {c: reference_column(header, rows, c) for c in numeric}
            for c in ["t", "x", "y", "z", "u", "v", "w", "p", "q", "r"]:
                np.testing.assert_allclose(df[c].to_numpy(), ref[c], rtol=1e-15)
            q = np.stack([ref[c] for c in ("qx", "qy", "qz", "qw")], axis=1)
            np.testing.assert_allclose(df[["qx", "qy", "qz", "qw"]].to_numpy(), q / np.linalg.norm(q, axis=1)[:, None],
                                       rtol=1e-12, atol=1e-15)
            for c in cmds:
                np.testing.assert_allclose(df[c].to_numpy(), np.clip(ref[c], -1, 1), rtol=1e-15)
            assert (np.diff(df["t"].to_numpy())[df["trial"].to_numpy()[1:] == df["trial"].to_numpy()[:-1]] > 0).all()
        assert sha(path) == before


@given(st.data())
@settings(max_examples=60, **QUICK)
def test_fuzz_log_csv(data):
    check_log(data.draw(corrupted_csv(LOG_TEXT)))


@pytest.mark.slow
@given(st.data())
@settings(max_examples=2000, **LONG)
def test_fuzz_log_csv_long(data):
    check_log(data.draw(corrupted_csv(LOG_TEXT)))


@given(st.data())
@settings(max_examples=25, **QUICK)
def test_fuzz_log_parquet(data):
    from corl_warp.io.logs import read_log

    df = pd.read_csv(io.StringIO(LOG_TEXT), dtype={"trial": str})
    bad = data.draw(corrupted_frame(df))
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "log.parquet"
        path.write_bytes(parquet_bytes(bad))
        before = sha(path)
        try:
            out = read_log(path)
        except InputError as e:
            assert names_file(e, path), e
        else:
            assert np.isfinite(out.select_dtypes("number").to_numpy(np.float64)).all()
            np.testing.assert_allclose(out["t"].to_numpy(), pd.to_numeric(bad["t"]).to_numpy(np.float64))
        assert sha(path) == before


# -- command files (corl-warp simulate) ----------------------------------------------------------------
COMMANDS_TEXT = "t,cmd0,cmd1,cmd2,cmd3,cmd4,cmd5\n0,0.5,0.5,0,0,0,0\n0.1,-0.2,0.3,0,0,0.1,0\n0.2,0,0,0,0,0,0\n"


def check_commands(data: bytes) -> None:
    from corl_warp.rollout import read_commands

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "cmds.csv"
        path.write_bytes(data)
        before = sha(path)
        try:
            t, cmd = read_commands(path, 6)
        except InputError as e:
            assert names_file(e, path), e
        else:
            header, rows = reference_rows(data)
            assert sorted(c for c in header if c.startswith("cmd")) == [f"cmd{k}" for k in range(6)]
            np.testing.assert_allclose(t, reference_column(header, rows, "t"), rtol=1e-15)
            for k in range(6):
                np.testing.assert_allclose(cmd[:, k], np.clip(reference_column(header, rows, f"cmd{k}"), -1, 1))
            assert np.all(np.diff(t) > 0) and np.isfinite(t).all()
        assert sha(path) == before


@given(st.data())
@settings(max_examples=50, **QUICK)
def test_fuzz_command_file(data):
    check_commands(data.draw(corrupted_csv(COMMANDS_TEXT)))


# -- model files -------------------------------------------------------------------------------------
MODEL_TEXT = f'''description = "fuzz base"
vehicle = "{REFERENCE_VEHICLE}"

[[effect]]
name = "buoyancy"
volume = 0.026
cob = [0.0, 0.0, 0.02]

[[effect]]
name = "linear_drag"
d_pos = [18.0, 30.0, 60.0, 1.0, 2.0, 2.0]
d_neg = [20.0, 32.0, 55.0, 1.1, 2.1, 1.9]

[[effect]]
name = "quadratic_drag"
c = [40.0, 70.0, 140.0, 1.0, 2.5, 3.0]

[[effect]]
name = "added_mass"
m_a = [8.0, 15.0, 25.0, 0.2, 0.5, 0.5]

[[effect]]
name = "current"
v_c = [0.1, -0.05, 0.0]

[[effect]]
name = "net_buoyancy"
delta_B = 1.5
'''
MODEL_VALUES = ["nan", "inf", "-inf", "1e300", "1e39", "1e13", "1e12", "-1", "0", "4.5", '"x"', "true", "[]",
                "[1, 2]", "[[1, 2, 3]]", "1e-300", "-0.0", "{a = 1}", '"nan"']


@st.composite
def corrupted_model(draw) -> bytes:
    lines = MODEL_TEXT.split("\n")
    for _ in range(draw(st.integers(1, 3))):
        if not lines:
            break
        op = draw(st.sampled_from(["number", "number", "number", "delete", "duplicate", "swap", "insert",
                                   "rename", "truncate", "bytes", "value"]))
        i = draw(st.integers(0, len(lines) - 1))
        if op == "number":
            nums = [m.span() for m in re.finditer(r"-?\d+\.?\d*(e-?\d+)?", lines[i])]
            if nums:
                a, b = draw(st.sampled_from(nums))
                lines[i] = lines[i][:a] + draw(st.sampled_from(MODEL_VALUES)) + lines[i][b:]
        elif op == "value" and " = " in lines[i]:
            lines[i] = lines[i].split(" = ")[0] + " = " + draw(st.sampled_from(MODEL_VALUES))
        elif op == "delete":
            lines.pop(i)
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "insert":
            lines.insert(i, draw(st.sampled_from(["[[effect]]", 'name = "nope"', "x = 1", "= =", "[effect]",
                                                  'name = "coupled_drag"', 'vehicle = "nowhere.usda"',
                                                  'weights = "x.pt"', "grid = 4.5"])))
        elif op == "rename":
            names = ["buoyancy", "linear_drag", "quadratic_drag", "added_mass", "current", "net_buoyancy",
                     "thruster_lag", "cob_offset", "nope"]
            lines[i] = re.sub(r'name = "\w+"', f'name = "{draw(st.sampled_from(names))}"', lines[i])
        elif op == "truncate":
            lines = lines[:i]
        elif op == "bytes":
            text = "\n".join(lines)
            return text.encode()[:draw(st.integers(0, len(text)))] + draw(st.binary(min_size=1, max_size=20))
    return "\n".join(lines).encode()


def check_model(data: bytes, wrench: bool) -> None:
    from corl_warp.model import load_model

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "m.toml"
        path.write_bytes(data)
        before = sha(path)
        try:
            model = load_model(path)
        except InputError as e:
            assert names_file(e, path), e
        else:
            doc = tomllib.loads(data.decode())  # the reference reading of an accepted file
            assert [e["name"] for e in doc["effect"]] == model.effect_names
            for raw, eff in zip(doc["effect"], model.effects):
                for key, value in raw.items():
                    if key == "name" or eff.param(key).kind != "float":
                        continue
                    np.testing.assert_array_equal(eff.values[key].reshape(-1), np.asarray(value, float).reshape(-1))
            for eff in model.effects:
                for key, arr in eff.values.items():
                    if eff.param(key).kind == "float":
                        assert np.isfinite(arr).all() and (np.abs(arr) <= PARAM_LIMIT).all()
            if wrench:
                from corl_warp.simulator import Simulator

                nu = np.random.default_rng(0).uniform(-2, 2, (8, 6)).astype(np.float32)
                try:  # per-world rows (``volume = [1, 2]``) that are not one per world are refused here
                    w = Simulator(model, num_worlds=8, device="cpu", check_every=0).hydro_wrench(nu)
                except InputError as e:
                    assert names_file(e, path), e
                else:
                    assert np.isfinite(w).all()
        assert sha(path) == before


@given(corrupted_model())
@settings(max_examples=40, **QUICK)
def test_fuzz_model_file(data):
    check_model(data, wrench=False)


@given(corrupted_model())
@settings(max_examples=8, **QUICK)
def test_fuzz_model_file_wrench_is_finite(data):
    check_model(data, wrench=True)


@pytest.mark.slow
@given(corrupted_model())
@settings(max_examples=600, **LONG)
def test_fuzz_model_file_long(data):
    check_model(data, wrench=True)


# -- vehicle USD -------------------------------------------------------------------------------------
USD_TEXT = REFERENCE_VEHICLE.read_text()
USD_LINES = USD_TEXT.split("\n")
#: attribute lines with short values (the hull mesh's arrays excluded)
USD_ATTRS = [i for i, ln in enumerate(USD_LINES) if " = " in ln and len(ln) < 200]
USD_VALUES = ["nan", "inf", "-inf", "1e39", "1e300", "-1", "0", "1e12", '"x"', "(1, 2)", "(nan, 0, 0)", "(1e39, 0, 0)",
              "[]", "4.5", "(0, 0, 0)", "(1, 0, 0, 0)"]


@st.composite
def corrupted_usd(draw) -> bytes:
    lines = list(USD_LINES)
    op = draw(st.sampled_from(["value", "value", "value", "delete", "truncate", "bytes", "duplicate"]))
    i = draw(st.sampled_from(USD_ATTRS))
    if op == "value":
        lines[i] = lines[i].split(" = ")[0] + " = " + draw(st.sampled_from(USD_VALUES))
    elif op == "delete":
        lines.pop(i)
    elif op == "duplicate":
        lines.insert(i, lines[i])
    text = "\n".join(lines).encode()
    if op == "truncate":
        return text[:draw(st.integers(0, len(text)))]
    if op == "bytes":
        pos = draw(st.integers(0, len(text)))
        return text[:pos] + draw(st.binary(min_size=1, max_size=32)) + text[pos:]
    return text


def _usd_figure(text: str, name: str) -> float:
    return float(re.search(rf"{re.escape(name)} = ([^\s]+)", text).group(1))


_counter = iter(range(10 ** 9))


def check_usd(data: bytes) -> None:
    from corl_warp.vehicle import MASS_LIMIT, VOLUME_LIMIT, load_vehicle

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"v{next(_counter)}.usda"  # a new name each time: USD caches layers by path
        path.write_bytes(data)
        before = sha(path)
        try:
            v = load_vehicle(path)
        except InputError as e:
            assert names_file(e, path), e
        else:
            text = data.decode("utf-8", errors="replace")
            assert 0 < v.mass <= MASS_LIMIT and 0 < v.volume <= VOLUME_LIMIT
            assert v.mass == pytest.approx(_usd_figure(text, "physics:mass"), rel=1e-6)
            assert v.volume == pytest.approx(_usd_figure(text, "corl:volume"), rel=1e-6)
            for arr in (v.inertia, v.com, v.cob, v.thruster_pos, v.thruster_dir, v.hull_vertices):
                assert np.isfinite(arr).all()
            assert v.hull_faces.min() >= 0 and v.hull_faces.max() < len(v.hull_vertices)
            assert np.all(np.linalg.eigvalsh(v.inertia) > 0)
        assert sha(path) == before


@given(corrupted_usd())
@settings(max_examples=40, **QUICK)
def test_fuzz_vehicle_usd(data):
    check_usd(data)


@pytest.mark.slow
@given(corrupted_usd())
@settings(max_examples=800, **LONG)
def test_fuzz_vehicle_usd_long(data):
    check_usd(data)


# -- SDM files ---------------------------------------------------------------------------------------
SDM_BYTES = REFERENCE_SDM.read_bytes()


@st.composite
def corrupted_sdm(draw) -> bytes:
    data = bytearray(SDM_BYTES)
    op = draw(st.sampled_from(["truncate", "flip", "flip", "zero"]))
    if op == "truncate":
        return bytes(data[:draw(st.integers(0, len(data)))])
    for _ in range(draw(st.integers(1, 8))):
        i = draw(st.integers(0, len(data) - 1))
        data[i] = draw(st.integers(0, 255)) if op == "flip" else 0
    return bytes(data)


def check_sdm(data: bytes) -> None:
    import torch

    from corl_warp.sdm.file import load_sdm

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "sdm.pt"
        path.write_bytes(data)
        before = sha(path)
        try:
            model, md = load_sdm(path)
        except InputError as e:
            assert names_file(e, path), e
        else:
            nu = torch.tensor(np.random.default_rng(0).uniform(-1, 1, (16, 6)), dtype=torch.float32)
            with torch.no_grad():
                assert torch.isfinite(model(nu)).all()
        assert sha(path) == before


@given(corrupted_sdm())
@settings(max_examples=12, **QUICK)
def test_fuzz_sdm_file(data):
    check_sdm(data)


@pytest.mark.slow
@given(corrupted_sdm())
@settings(max_examples=300, **LONG)
def test_fuzz_sdm_file_long(data):
    check_sdm(data)


# -- the command line, end to end (in process) -------------------------------------------------------------
CLI_MODEL = '[[effect]]\nname = "buoyancy"\n[[effect]]\nname = "inertia_box"\n'
VELOCITY_TEXT = pd.DataFrame(np.round(np.random.default_rng(3).uniform(-1, 1, (6, 6)), 5),
                             columns=list("uvwpqr")).to_csv(index=False)


def run_cli(argv, capsys) -> tuple[int, str]:
    from corl_warp.cli import main

    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:
        rc = e.code
    return rc, capsys.readouterr().err


def check_cli(capsys, command: str, data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        (d / "m.toml").write_text(CLI_MODEL)
        src = d / ("vel.csv" if command == "wrench" else "cmds.csv")
        src.write_bytes(data)
        out = d / "out.csv"
        before = {p.name: sha(p) for p in d.iterdir()}
        if command == "wrench":
            argv = ["wrench", "--model", d / "m.toml", "--table", src, "--out", out]
        else:
            argv = ["simulate", "--model", d / "m.toml", "--commands", src, "--out", out, "--dt", "0.05"]
        rc, err = run_cli(argv, capsys)
        assert rc in (0, 1), err
        assert {p.name: sha(p) for p in d.iterdir() if p.name in before} == before  # no input changed
        assert sorted(p.name for p in d.iterdir()) == sorted([*before, *(["out.csv"] if rc == 0 else [])])  # no temp
        if rc == 1:
            assert "error:" in err and (str(src) in err or src.name in err), err
        else:
            got = pd.read_csv(out)
            num = got.select_dtypes("number").to_numpy(np.float64)
            assert np.isfinite(num).all() and len(got) >= 1


@given(st.data())
@settings(max_examples=6, **QUICK)
def test_fuzz_cli_wrench(capsys, data):
    check_cli(capsys, "wrench", data.draw(corrupted_csv(VELOCITY_TEXT)))


@given(st.data())
@settings(max_examples=6, **QUICK)
def test_fuzz_cli_simulate(capsys, data):
    check_cli(capsys, "simulate", data.draw(corrupted_csv(COMMANDS_TEXT)))


@pytest.mark.slow
@given(st.data(), st.sampled_from(["wrench", "simulate"]))
@settings(max_examples=150, **LONG)
def test_fuzz_cli_long(capsys, data, command):
    check_cli(capsys, command, data.draw(corrupted_csv(VELOCITY_TEXT if command == "wrench" else COMMANDS_TEXT)))
