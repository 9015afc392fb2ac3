"""Model files and vehicle USDs: good ones load, bad ones say which line, prim or attribute is wrong."""

import numpy as np
import pytest

from corl_warp import InputError, load_model, load_vehicle
from corl_warp.scenes.authoring import ThrusterDef, VehicleDef, write_vehicle_usd
from corl_warp.assets import REFERENCE_VEHICLE


def write(tmp_path, text, name="m.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD = f'''vehicle = "{REFERENCE_VEHICLE}"

[[effect]]
name = "buoyancy"

[[effect]]
name = "linear_drag"
d = [12.0, 18.0, 20.0, 1.5, 2.5, 2.0]

[[effect]]
name = "added_mass"
m_a = [5.0, 10.0, 20.0, 0.1, 0.2, 0.2]
'''


def test_good_model_loads_and_round_trips(tmp_path):
    m = load_model(write(tmp_path, GOOD))
    assert m.effect_names == ["buoyancy", "linear_drag", "added_mass"]
    np.testing.assert_allclose(m.effect("linear_drag").values["d_pos"][0], [12, 18, 20, 1.5, 2.5, 2.0])
    out = m.save(tmp_path / "copy.toml")
    again = load_model(out)
    assert again.effect_names == m.effect_names
    np.testing.assert_allclose(again.effect("added_mass").values["m_a"], m.effect("added_mass").values["m_a"])
    assert again.vehicle.mass == m.vehicle.mass


def test_with_effect_replaces_in_place_and_adds_at_the_end(tmp_path):
    m = load_model(write(tmp_path, GOOD))
    old = m.effect("linear_drag")
    r = m.with_effect("linear_drag", d=[1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert r.effect_names == ["buoyancy", "linear_drag", "added_mass"]  # same place
    np.testing.assert_allclose(r.effect("linear_drag").values["d_pos"][0], [1, 2, 3, 4, 5, 6])
    assert r.effect("linear_drag").where == old.where  # errors still name the model file's line
    assert m.effect("linear_drag") is old  # the original is untouched
    a = m.with_effect("current", v_c=[0.1, 0.0, 0.0])
    assert a.effect_names == ["buoyancy", "linear_drag", "added_mass", "current"]


def test_vehicle_resolves_from_the_package(tmp_path):
    m = load_model(write(tmp_path, 'vehicle = "assets/usd/reference_auv.usda"\n[[effect]]\nname = "buoyancy"\n'))
    assert m.vehicle.num_thrusters == 6


@pytest.mark.parametrize("text, line, words", [
    ('[[effect]]\nname = "buoyancy"\n\n[[effect]]\nname = "magic_drag"\n', 5, ["unknown effect", "magic_drag"]),
    ('[[effect]]\nname = "linear_drag"\nd = [1.0, 2.0, 3.0]\n', 3, ["'d'", "6 values", "got 3"]),
    ('[[effect]]\nname = "quadratic_drag"\nc = [1.0, 2.0, 3.0, 4.0, 5.0, -6.0]\n', 3, ["'c'", "[0.0, inf]"]),
    ('[[effect]]\nname = "buoyancy"\nvolum = 0.02\n', 3, ["unknown parameter 'volum'", "volume"]),
    ('[[effect]]\nname = "linear_drag"\nd = [1, 2, 3, 4, 5, 6]\nd_pos = [1, 2, 3, 4, 5, 6]\n', 2, ["either 'd'"]),
    ('[[effect]]\nname = "buoyancy"\n[[effect]]\nname = "buoyancy"\n', 4, ["appears twice"]),
    ('[[effect]]\nname = "current"\nv_c = ["a", 1, 2]\n', 3, ["'v_c'", "numeric"]),
    ('vehical = "x.usda"\n', 1, ["unknown key 'vehical'"]),
    ('vehicle = "nowhere.usda"\n', 1, ["nowhere.usda", "not found"]),
])
def test_bad_model_names_the_line(tmp_path, text, line, words):
    p = write(tmp_path, text)
    with pytest.raises(InputError) as e:
        load_model(p)
    msg = str(e.value)
    assert f"{p}, line {line}" in msg, msg
    for w in words:
        assert w in msg, msg


def test_toml_syntax_error_names_the_line(tmp_path):
    p = write(tmp_path, '[[effect]]\nname = "buoyancy"\nvolume = = 3\n')
    with pytest.raises(InputError, match=r"line 3"):
        load_model(p)


def _vd(**kw):
    base = dict(name="v", mass=10.0, inertia=(0.1, 0.2, 0.3), volume=0.01, cob=(0, 0, 0.01), hull_extents=(0.5, 0.3, 0.2),
                thrusters=[ThrusterDef("t", (0, 0, 0), (1, 0, 0))])
    base.update(kw)
    return VehicleDef(**base)


def test_usd_without_mass_is_refused(tmp_path):
    from pxr import Usd, UsdPhysics

    p = write_vehicle_usd(_vd(), tmp_path / "v.usda")
    stage = Usd.Stage.Open(str(p))
    prim = stage.GetPrimAtPath("/v")
    prim.RemoveAPI(UsdPhysics.MassAPI)
    for a in ("physics:mass", "physics:diagonalInertia", "physics:centerOfMass", "physics:principalAxes"):
        prim.RemoveProperty(a)
    stage.GetRootLayer().Save()
    with pytest.raises(InputError, match=r"v\.usda.*/v.*MassAPI"):
        load_vehicle(p)


def test_usd_without_thrusters_is_refused(tmp_path):
    p = write_vehicle_usd(_vd(thrusters=[]), tmp_path / "v.usda")
    with pytest.raises(InputError, match=r"v\.usda: no thrusters under /v"):
        load_vehicle(p)


def test_usd_with_bad_thruster_direction_names_the_prim(tmp_path):
    p = write_vehicle_usd(_vd(thrusters=[ThrusterDef("t0", (0, 0, 0), (1, 1, 0))]), tmp_path / "v.usda")
    with pytest.raises(InputError, match=r"/v/thrusters/t0.*unit vector"):
        load_vehicle(p)


def test_another_vehicle_is_another_usd(tmp_path):
    p = write_vehicle_usd(_vd(mass=42.0, volume=0.05), tmp_path / "big.usda")
    m = load_model(write(tmp_path, f'vehicle = "big.usda"\n[[effect]]\nname = "buoyancy"\n'))
    assert m.vehicle.mass == 42.0 and m.vehicle.num_thrusters == 1
    np.testing.assert_allclose(m.effect("buoyancy").values["volume"][0], 0.05)


def test_vehicle_is_read_as_the_file_is_on_disk_while_another_stage_holds_it(tmp_path):
    """USD keeps one layer per open file: a stage held elsewhere in the process (with unsaved edits, or
    opened before the file changed) must not stand in for the file."""
    from pxr import Usd

    from corl_warp.assets import resolve_asset

    text = resolve_asset(REFERENCE_VEHICLE).read_text()
    line = "physics:centerOfMass = (0, 0, 0)"
    assert line in text
    p = tmp_path / "v.usda"
    p.write_text(text)
    held = Usd.Stage.Open(str(p))
    held.GetDefaultPrim().GetAttribute("physics:centerOfMass").Set((0.05, 0.0, -0.02))  # unsaved, in memory
    np.testing.assert_allclose(load_vehicle(p).com, [0.0, 0.0, 0.0])
    p.write_text(text.replace(line, "physics:centerOfMass = (0, 0, -0.03)"))  # changed on disk, ``held`` open
    np.testing.assert_allclose(load_vehicle(p).com, [0.0, 0.0, -0.03], atol=1e-7)
    assert held.GetRootLayer().identifier.endswith("v.usda")  # held open throughout
