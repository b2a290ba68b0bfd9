"""Parameter files: defaults load; each invalid file is refused with one error naming the field."""

from __future__ import annotations

import pytest

from quadgen.model.params import ParamsError, load_params


def test_defaults_are_the_papers(params):
    assert params.vehicle.m == 1.2 and params.vehicle.Tmax == 8.43
    assert params.gains.kP2_att == 11.467 and params.gains.kD_att == 0.81905
    assert params.steps_per_agent == 20 and params.episode_steps == 900
    assert abs(params.controller.dt - 1 / 400) < 1e-15


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[vehicle]\nm = -1.2\n", "vehicle.m"),
        ("[vehicle]\nIzz = -0.01\n", "vehicle.Izz"),
        ("[vehicle]\nIzz = 0.5\n", "triangle inequality"),
        ("[vehicle]\nTmax = 2.0\n", "vehicle.Tmax"),
        ("[gains]\nkP2_att = nan\n", "gains.kP2_att"),
        ("[gains]\nkP9 = 1.0\n", "gains.kP9"),
        ("[wings]\nspan = 1.0\n", "wings"),
        ("[controller]\nrate_hz = 333.0\n", "controller.rate_hz"),
        ("[vehicle]\nm = \"heavy\"\n", "vehicle.m"),
        ("[simulation]\nrk4_substeps = 0\n", "simulation.rk4_substeps"),
    ],
)
def test_invalid_files_are_refused(tmp_path, text, needle):
    path = tmp_path / "p.toml"
    path.write_text(text)
    with pytest.raises(ParamsError) as info:
        load_params(path)
    message = str(info.value)
    assert needle in message, message
    assert str(path) in message


def test_partial_override_keeps_defaults(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[vehicle]\nm = 1.5\n")
    p = load_params(path)
    assert p.vehicle.m == 1.5 and p.vehicle.Ixx == 0.0131


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ParamsError, match="not found"):
        load_params(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle\nm=")
    with pytest.raises(ParamsError, match="not valid TOML"):
        load_params(bad)


def test_the_note_names_what_a_file_left_to_the_papers_values(tmp_path):
    from quadgen.sim.conditions.params_record import params_note, params_toml

    assert params_note(load_params()) is None
    part = tmp_path / "part.toml"
    part.write_text("[vehicle]\nm = 1.3\n")
    note = params_note(load_params(part))
    assert note is not None and "sets 1 of" in note and "keep the paper's values" in note
    full = tmp_path / "full.toml"
    full.write_text(params_toml(load_params(part)))
    assert params_note(load_params(full)) is None          # every field set: nothing left to say
