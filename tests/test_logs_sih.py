"""`quadgen identify` on real PX4 v1.14 SITL logs of SIH vehicles with known parameters.

tests/data/sih_*.ulg.gz are 30 s excerpts (bench/identify_sih.py --excerpts) of two SIH flights:
quadgen's vehicle (motor time constant 50 ms) and a heavier one with unequal roll and pitch arms
(80 ms).  The truth comes from the SIH parameters each log records (SIH's model: per-motor thrust
SIH_T_MAX u_i, torque arms SIH_L_ROLL/L_PITCH, yaw torque SIH_Q_MAX, motor lag SIH_T_TAU).
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from quadgen.logs.identify_report import identify_log
from quadgen.logs.reader import open_log
from quadgen.logs.segments import Window
from quadgen.model.params import params_from_dict

DATA = Path(__file__).resolve().parent / "data"


@pytest.mark.parametrize("name", ["sih_quadgen_tau50", "sih_second_tau80"])
def test_identify_meets_the_targets_on_sih(name):
    path = DATA / f"{name}.ulg.gz"
    p = open_log(path).params()
    g = 9.80665  # SIH's gravity
    truth = {
        "hover_ratio": p["SIH_MASS"] * g / (4 * p["SIH_T_MAX"]),
        "motor_tau_s": p["SIH_T_TAU"],
        "roll_inertia_ratio": p["SIH_IXX"] / (p["SIH_L_ROLL"] * p["SIH_T_MAX"]),
        "pitch_inertia_ratio": p["SIH_IYY"] / (p["SIH_L_PITCH"] * p["SIH_T_MAX"]),
        "yaw_inertia_ratio": p["SIH_IZZ"] / p["SIH_Q_MAX"],
    }
    # The base parameters a user measures: mass, roll arm (l = L_ROLL sqrt 2), yaw torque ratio.
    base = params_from_dict({"vehicle": {"m": p["SIH_MASS"], "l": p["SIH_L_ROLL"] / math.sqrt(0.5),
                                         "cD_cL": p["SIH_Q_MAX"] / p["SIH_T_MAX"]}})
    report, text = identify_log(path, Window(), base)
    fit = {k: v["value"] for k, v in report["fit"].items()}
    assert report["used_s"] >= 25
    assert fit["hover_ratio"] == pytest.approx(truth["hover_ratio"], rel=0.05)
    assert fit["motor_tau_s"] == pytest.approx(truth["motor_tau_s"], rel=0.25)
    for axis in ("roll", "pitch", "yaw"):
        key = f"{axis}_inertia_ratio"
        assert fit[key] == pytest.approx(truth[key], rel=0.20), key
    # The fitted absolute constants follow with the base geometry.
    der = {k: v["value"] for k, v in report["derived"].items()}
    assert der["Tmax"] == pytest.approx(p["SIH_T_MAX"], rel=0.05)
    assert der["Ixx"] == pytest.approx(p["SIH_IXX"], rel=0.25)
    assert "[vehicle]" in text
