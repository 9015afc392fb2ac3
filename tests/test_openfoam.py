"""OpenFOAM forces function-object output (the v1912 layout of force.dat / moment.dat)."""

from __future__ import annotations

import numpy as np
import pytest

from corl_warp.errors import InputError
from corl_warp.io.openfoam import openfoam_cases_to_table, read_forces_dat, read_openfoam_forces
from corl_warp.io.tables import REQUIRED_COLUMNS

TOL = 1e-12  # values are parsed from text written with %.8e: compare with the numbers as written


def _vec(a):
    return "(" + " ".join(f"{x:.8e}" for x in a) + ")"


def _write_dat(path, title, times, total, pressure=None, viscous=None, cofr=(0.0, 0.0, 0.0)):
    """Write a force.dat/moment.dat exactly as OpenFOAM v1912 does (tab-separated, vectors in ())."""
    pressure = total * 0.9 if pressure is None else pressure
    viscous = total - pressure if viscous is None else viscous
    lines = [f"# {title}", f"# CofR          : {_vec(cofr)}", "#",
             "# Time          \t(total_x total_y total_z)\t(pressure_x pressure_y pressure_z)\t"
             "(viscous_x viscous_y viscous_z)"]
    for t, a, b, c in zip(times, total, pressure, viscous):
        lines.append(f"{t:<16g}\t{_vec(a)}\t{_vec(b)}\t{_vec(c)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


def _round(a):
    return np.array([[float(f"{x:.8e}") for x in row] for row in np.atleast_2d(a)])


def _case(root, name="case_u1", n=150, start=1, seed=0, cofr=(0.0, 0.0, 0.0)):
    rng = np.random.default_rng(seed)
    t = np.arange(start, start + n, dtype=float)
    F = _round(np.array([-10.45, 0.03, 0.002]) + 0.1 * rng.normal(size=(n, 3)))
    M = _round(np.array([0.01, -0.2, 0.05]) + 0.01 * rng.normal(size=(n, 3)))
    d = root / name / "postProcessing" / "forces" / f"{start - 1:g}"
    _write_dat(d / "force.dat", "Force", t, F, cofr=cofr)
    _write_dat(d / "moment.dat", "Moment", t, M, cofr=cofr)
    return root / name, t, F, M


def test_note_example_line(tmp_path):
    """The exact line of the note parses to its numbers."""
    p = tmp_path / "force.dat"
    p.write_text("# Force\n# CofR          : (0.00000000e+00 0.00000000e+00 0.00000000e+00)\n#\n"
                 "# Time          \t(total_x total_y total_z)\t(pressure_x pressure_y pressure_z)\t"
                 "(viscous_x viscous_y viscous_z)\n"
                 "185             \t(-1.04483568e+01 1.79233299e-02 2.01015690e-03)\t"
                 "(-9.91467317e+00 1.0e-02 2.0e-03)\t(-5.33683622e-01 7.9233299e-03 1.015690e-05)\n")
    d = read_forces_dat(p)
    assert d["time"].tolist() == [185.0]
    assert d["total"][0].tolist() == [-1.04483568e+01, 1.79233299e-02, 2.01015690e-03]
    assert d["pressure"][0, 0] == -9.91467317e+00 and d["viscous"][0, 0] == -5.33683622e-01
    assert d["cofr"].tolist() == [0.0, 0.0, 0.0]


def test_mean_std_of_last_n(tmp_path):
    case, t, F, M = _case(tmp_path)
    res = read_openfoam_forces(case, velocity=(1, 0, 0, 0, 0, 0), n_avg=100)
    W = np.hstack([F, M])[-100:]
    np.testing.assert_allclose(res["wrench"], W.mean(axis=0), rtol=0, atol=TOL)
    np.testing.assert_allclose(res["wrench_std"], W.std(axis=0), rtol=0, atol=TOL)
    assert res["wrench"][0] < 0  # fluid on body opposes +x motion: no sign flip
    np.testing.assert_allclose(res["pressure"][:3], (_round(F * 0.9)[-100:]).mean(axis=0), atol=1e-10)
    assert res["n_iterations"] == 150 and res["n_avg"] == 100
    assert res["time"] == (t[50], t[-1])
    assert res["velocity"].tolist() == [1, 0, 0, 0, 0, 0]


def test_restart_concatenated_by_time(tmp_path):
    """A restart folder (named by its start time) replaces the earlier rows from its first time on."""
    case, t, F, M = _case(tmp_path, n=120, start=1)  # times 1..120 in forces/0
    t2 = np.arange(101, 181, dtype=float)  # restarted from 100: times 101..180 in forces/100
    F2, M2 = _round(np.full((80, 3), -20.0) + np.arange(80)[:, None]), _round(np.full((80, 3), 1.0))
    d = case / "postProcessing" / "forces" / "100"
    _write_dat(d / "force.dat", "Force", t2, F2)
    _write_dat(d / "moment.dat", "Moment", t2, M2)
    res = read_openfoam_forces(case, n_avg=100)
    assert res["n_iterations"] == 100 + 80
    W = np.vstack([np.hstack([F, M])[:100], np.hstack([F2, M2])])[-100:]
    np.testing.assert_allclose(res["wrench"], W.mean(axis=0), atol=TOL)
    assert res["time"] == (81.0, 180.0)


def test_moment_transfer_to_com(tmp_path):
    case, t, F, M = _case(tmp_path, cofr=(0.1, 0.0, 0.0))
    res = read_openfoam_forces(case, n_avg=10, com=(0.0, 0.0, 0.05))
    r = np.array([0.1, 0.0, -0.05])  # cofr - com
    expect = (M[-10:] + np.cross(r, F[-10:])).mean(axis=0)
    np.testing.assert_allclose(res["wrench"][3:], expect, atol=1e-10)
    np.testing.assert_allclose(res["wrench"][:3], F[-10:].mean(axis=0), atol=TOL)
    assert res["cofr"].tolist() == [0.1, 0.0, 0.0]


def test_cases_to_table(tmp_path):
    c1, *_ = _case(tmp_path, "u1", seed=1)
    c2, _, F2, M2 = _case(tmp_path, "u05", seed=2)
    df = openfoam_cases_to_table([(c1, (1, 0, 0, 0, 0, 0)), (c2, (0.5, 0, 0, 0, 0, 0))], kind="linear", n_avg=50)
    assert list(df.columns[:12]) == list(REQUIRED_COLUMNS)
    assert df["u"].tolist() == [1.0, 0.5] and df["kind"].tolist() == ["linear"] * 2
    assert df["case"].tolist() == [str(c1), str(c2)]
    np.testing.assert_allclose(df.loc[1, "Fx"], F2[-50:, 0].mean(), atol=TOL)
    np.testing.assert_allclose(df.loc[1, "My_std"], M2[-50:, 1].std(), atol=TOL)
    with pytest.raises(InputError, match=r"u1: kind 'linear' requires p, q, r = 0"):
        openfoam_cases_to_table([(c1, (1, 0, 0, 0, 0, 1))], kind="linear")
    with pytest.raises(InputError, match="kind must be one of"):
        openfoam_cases_to_table([(c1, (1, 0, 0, 0, 0, 0))], kind="fast")


def test_malformed_line_names_file_and_line(tmp_path):
    case, *_ = _case(tmp_path, n=5)
    f = case / "postProcessing" / "forces" / "0" / "force.dat"
    lines = f.read_text().splitlines()
    lines[6] = lines[6].replace(")\t(", "\t(", 1)  # a vector loses its closing parenthesis (line 7)
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"force\.dat, line 7: malformed data line"):
        read_openfoam_forces(case, n_avg=1)
    lines[6] = "3\t(1 2)\t(1 2 3)\t(1 2 3)"  # a 2-vector
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"force\.dat, line 7"):
        read_openfoam_forces(case, n_avg=1)
    lines[6] = "3\t(1 nan 3)\t(1 2 3)\t(1 2 3)"
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"force\.dat, line 7: non-finite"):
        read_openfoam_forces(case, n_avg=1)


def test_missing_files(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        read_openfoam_forces(tmp_path / "nocase")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"empty: no 'postProcessing/forces' folder"):
        read_openfoam_forces(tmp_path / "empty")
    case, *_ = _case(tmp_path, n=5)
    (case / "postProcessing" / "forces" / "0" / "moment.dat").unlink()
    with pytest.raises(InputError, match=r"forces/0: missing 'moment\.dat'"):
        read_openfoam_forces(case, n_avg=1)


def test_too_few_iterations_and_mismatched_times(tmp_path):
    case, *_ = _case(tmp_path, n=20)
    with pytest.raises(InputError, match=r"only 20 iterations written, fewer than n_avg=100"):
        read_openfoam_forces(case)
    m = case / "postProcessing" / "forces" / "0" / "moment.dat"
    m.write_text("\n".join(m.read_text().splitlines()[:-1]) + "\n")
    with pytest.raises(InputError, match=r"force\.dat and moment\.dat have different times"):
        read_openfoam_forces(case, n_avg=5)


def test_header_only_file(tmp_path):
    p = tmp_path / "force.dat"
    p.write_text("# Force\n# CofR : (0 0 0)\n#\n# Time\t(total_x total_y total_z)\n")
    with pytest.raises(InputError, match=r"force\.dat: no data lines"):
        read_forces_dat(p)
