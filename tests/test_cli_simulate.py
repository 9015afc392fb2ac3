"""`corl-warp simulate` and `corl-warp wrench`, end to end through the command line."""

import numpy as np
import pandas as pd
import pytest

import reference as ref
from corl_warp.cli import main
from corl_warp.io.logs import read_log

MODEL = '[[effect]]\nname = "buoyancy"\n[[effect]]\nname = "inertia_box"\n'


@pytest.fixture
def model_file(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text(MODEL)
    return p


def test_simulate_surge_writes_a_valid_log(tmp_path, model_file, vehicle):
    cmds = tmp_path / "cmds.csv"
    pd.DataFrame({"t": [0.0, 2.0], **{f"cmd{j}": [0.6 if j < 2 else 0.0, 0.0] for j in range(6)}}).to_csv(cmds,
                                                                                                       index=False)
    out = tmp_path / "log.csv"
    assert main(["simulate", "--model", str(model_file), "--commands", str(cmds), "--out", str(out),
                 "--duration", "3.0"]) == 0
    log = read_log(out)
    assert len(log) == 151 and np.isclose(log.t.iloc[-1], 3.0)
    assert np.all(log.cmd0.iloc[:100] == 0.6) and np.all(log.cmd0.iloc[100:] == 0.0)  # held until the next row
    # starts at rest at the origin, then surges forward; after the cut it slows down
    np.testing.assert_allclose(log.iloc[0][["x", "y", "z", "u", "v", "w"]].to_numpy(dtype=float), 0.0)
    assert log.u.iloc[100] > 0.3 and log.u.iloc[-1] < log.u.iloc[100]
    # the first step matches Newton-free arithmetic: du = F dt / m with F from the thrust curve
    f = ref.thruster_wrench(np.array([0.6, 0.6, 0, 0, 0, 0]), vehicle)[0]
    np.testing.assert_allclose(log.u.iloc[1], f / vehicle.mass * 0.02, rtol=2e-3)


def test_simulate_rejects_bad_commands(tmp_path, model_file, capsys):
    cmds = tmp_path / "cmds.csv"
    cmds.write_text("t,cmd0,cmd1,cmd2,cmd3,cmd4,cmd5\n0,0,0,0,0,0,0\n1,1.5,0,0,0,0,0\n")
    out = tmp_path / "log.csv"
    assert main(["simulate", "--model", str(model_file), "--commands", str(cmds), "--out", str(out)]) == 1
    assert "row 2, column 'cmd0'" in capsys.readouterr().err and not out.exists()


def test_wrench_matches_numpy_reference(tmp_path, model_file, vehicle, rng):
    nu = rng.uniform(-1, 1, size=(50, 6))
    table = tmp_path / "vel.csv"
    pd.DataFrame(nu, columns=list("uvwpqr")).assign(case=[f"c{i}" for i in range(50)]).to_csv(table, index=False)
    out = tmp_path / "w.csv"
    assert main(["wrench", "--model", str(model_file), "--table", str(table), "--out", str(out)]) == 0
    got = pd.read_csv(out)
    assert list(got["case"]) == [f"c{i}" for i in range(50)]  # extra columns kept
    want = np.array([ref.inertia_box(n, vehicle.mass, np.diag(vehicle.inertia), vehicle.water_density,
                                     vehicle.water_viscosity) for n in nu])  # buoyancy is excluded
    np.testing.assert_allclose(got[["Fx", "Fy", "Fz", "Mx", "My", "Mz"]].to_numpy(), want, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("text, words", [
    ("u,v,w,p,q\n1,0,0,0,0\n", ["missing", "'r'"]),
    ("u,v,w,p,q,r\n1,0,0,0,0,0\n0,nan,0,0,0,0\n", ["column 'v'", "row 2"]),
])
def test_wrench_rejects_bad_tables(tmp_path, model_file, capsys, text, words):
    table = tmp_path / "bad.csv"
    table.write_text(text)
    out = tmp_path / "w.csv"
    assert main(["wrench", "--model", str(model_file), "--table", str(table), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert str(table) in err and all(w in err for w in words), err
    assert not out.exists()
