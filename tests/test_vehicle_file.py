"""Vehicle files (quadgen/model/vehicle_file.py): one vehicle's every property with units, validated on
its own; a missing, unknown, non-numeric or absurd property is one line naming the file and the key."""

from __future__ import annotations

import dataclasses

import pytest

from quadgen.model.params import load_params
from quadgen.model.vehicle_file import (
    REQUIRED,
    VehicleFile,
    VehicleFileError,
    load_vehicle_file,
    vehicle_from_table,
    vehicle_toml,
)

PAPER = {"m": 1.2, "l": 0.225, "Ixx": 0.0131, "Iyy": 0.0131, "Izz": 0.0234, "Tmax": 8.43, "cD_cL": 0.0237,
         "b": 3.1427e-7, "motor_tau_s": 0.05, "drag_xy": 0.15, "drag_z": 0.05}


def test_a_complete_vehicle_reads_writes_and_flies_into_the_parameters(tmp_path):
    vf = vehicle_from_table({**PAPER, "name": "paper+lag"})
    assert vf.vehicle.motor_tau_s == 0.05 and (vf.drag_xy, vf.drag_z) == (0.15, 0.05) and vf.name == "paper+lag"
    path = tmp_path / "paper.toml"
    path.write_text(vehicle_toml(vf))
    again = load_vehicle_file(path)
    assert dataclasses.replace(again, source=vf.source) == vf
    assert all(f"# {REQUIRED['m'][0]}, kg" in line for line in path.read_text().splitlines() if line.startswith("m ="))
    p = again.params()
    shipped = load_params()
    assert p.vehicle == dataclasses.replace(shipped.vehicle, motor_tau_s=0.05) and p.gains == shipped.gains
    assert p.source == str(path)


def test_the_vehicle_table_of_a_parameter_file(tmp_path):
    """A parameter file whose [vehicle] states every property is a vehicle file (its other tables are
    the controller's, not read here); the shipped defaults are not (no drag)."""
    path = tmp_path / "params.toml"
    body = "\n".join(f"{k} = {v!r}" for k, v in PAPER.items())
    path.write_text(f"[vehicle]\n{body}\n[gains]\nkP1_z = 9.0\n")
    assert load_vehicle_file(path).vehicle.m == 1.2
    with pytest.raises(VehicleFileError, match="'vehicle.drag_xy' .*is missing"):
        vehicle_from_table({k: v for k, v in PAPER.items() if not k.startswith("drag")})


@pytest.mark.parametrize("change, message", [
    ({"Tmax": None}, r"'vehicle.Tmax' \(maximum thrust of one motor, N\) is missing"),
    ({"mass": 1.2}, "unknown key 'vehicle.mass'"),
    ({"m": "1.2"}, r"'vehicle.m' must be a finite number \(total mass, kg\)"),
    ({"m": 1200.0, "Tmax": 8430.0}, r"'vehicle.Tmax' = 8430 is absurd|'vehicle.m' = 1200 is absurd"),
    ({"m": 0.0}, "'vehicle.m' = 0 is absurd"),
    ({"motor_tau_s": 50.0}, r"'vehicle.motor_tau_s' = 50 is absurd for a multicopter: expected \[0, 1\]"),
    ({"motor_tau_s": -0.01}, "'vehicle.motor_tau_s' = -0.01 is absurd"),
    ({"drag_z": -1.0}, "'vehicle.drag_z' = -1 is absurd"),
    ({"Ixx": 131.0, "Iyy": 131.0, "Izz": 234.0}, r"'vehicle.Ixx' = 131 kg m\^2 is .* m l\^2: absurd"),
    ({"Tmax": 200.0}, "thrust-to-weight ratio of 68"),
    ({"Tmax": 2.0}, "must exceed the weight"),
    ({"Izz": 0.03}, "triangle inequality"),
])
def test_bad_vehicles_are_one_line(tmp_path, change, message):
    table = {**PAPER, **change}
    table = {k: v for k, v in table.items() if v is not None}
    path = tmp_path / "bad.toml"
    body = "\n".join(f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"' for k, v in table.items())
    path.write_text(f"[vehicle]\n{body}\n")
    with pytest.raises(VehicleFileError, match=message) as exc:
        load_vehicle_file(path)
    assert str(exc.value).startswith(str(path)) and "\n" not in str(exc.value)


def test_files_that_are_not_vehicle_files(tmp_path):
    for text, message in (("m = 1.2\n", r"needs a \[vehicle\] table"), ("vehicle = 3\n", "must be a table"),
                          ("[vehicle\n", "not valid TOML")):
        path = tmp_path / "v.toml"
        path.write_text(text)
        with pytest.raises(VehicleFileError, match=message):
            load_vehicle_file(path)
    with pytest.raises(VehicleFileError, match="vehicle file not found"):
        load_vehicle_file(tmp_path / "none.toml")
    assert isinstance(vehicle_from_table(PAPER), VehicleFile)
