"""Reading ULog files: synthetic logs from tests/ulog_writer.py, cut and foreign files, missing topics."""

from __future__ import annotations

import numpy as np
import pytest

from quadgen.logs import signals
from quadgen.logs.errors import LogError
from quadgen.logs.reader import open_log, scan_messages
from quadgen.logs.segments import Window, airborne_segments, armed_segments, intervals_of
from quadgen.sim.engine.attitude import euler_zyx_to_quat
from tests import ulog_synth as S
from tests.ulog_writer import ulog_bytes


def _topics(n: int = 200):
    t = 1.0 + np.arange(n) * 0.01
    q = euler_zyx_to_quat(np.column_stack([0.1 * np.sin(t), np.zeros(n), np.full(n, 0.3)]))
    return [S.attitude(t, q), S.local_position(t, np.zeros((n, 3)), np.ones((n, 3)))]


def test_written_log_reads_back_through_pyulog(tmp_path):
    path = tmp_path / "a.ulg"
    path.write_bytes(ulog_bytes(_topics(), params={"MAV_TYPE": 2, "SIH_MASS": 1.5}))
    log = open_log(path)
    assert log.warnings == []
    assert log.topics() == ["vehicle_attitude", "vehicle_local_position"]
    att = signals.attitude(log)
    assert att.n == 200
    np.testing.assert_allclose(att.t[:2], [1.0, 1.01], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(att.values, axis=1), 1.0, atol=1e-6)
    assert log.params()["SIH_MASS"] == pytest.approx(1.5)
    assert log.mav_type() == 2 and not log.is_vtol()


def test_not_a_ulog_file(tmp_path):
    path = tmp_path / "notes.ulg"
    path.write_text("time,x,y\n0,1,2\n")
    with pytest.raises(LogError, match="not a ULog file"):
        open_log(path)
    with pytest.raises(LogError, match="empty file"):
        open_log(_empty(tmp_path))
    with pytest.raises(LogError, match="no such file"):
        open_log(tmp_path / "missing.ulg")
    with pytest.raises(LogError, match="is a folder"):
        open_log(tmp_path)


def _empty(tmp_path):
    p = tmp_path / "empty.ulg"
    p.write_bytes(b"")
    return p


def test_truncated_files(tmp_path):
    data = ulog_bytes(_topics(), params={"MAV_TYPE": 2})
    cut_header = tmp_path / "header.ulg"
    cut_header.write_bytes(data[:10])
    with pytest.raises(LogError, match="shorter than the 16-byte header"):
        open_log(cut_header)
    # Cut inside the definitions: no data at all.
    cut_defs = tmp_path / "defs.ulg"
    cut_defs.write_bytes(data[:120])
    with pytest.raises(LogError, match="holds no logged data.*cut after"):
        open_log(cut_defs)
    # Cut in the middle of the data: what was read is kept, with a warning naming the cut.
    half = len(data) // 2 + 5
    cut_data = tmp_path / "data.ulg"
    cut_data.write_bytes(data[:half])
    whole, size = scan_messages(data[:half])
    assert whole < size == half
    log = open_log(cut_data)
    assert len(log.warnings) == 1 and "truncated" in log.warnings[0] and f"byte {whole}" in log.warnings[0]
    n = signals.attitude(log).n
    assert 0 < n < 200


def test_missing_topics_are_named_in_one_line(tmp_path):
    path = tmp_path / "a.ulg"
    path.write_bytes(ulog_bytes(_topics()))
    log = open_log(path)
    with pytest.raises(LogError) as exc:
        log.require({"vehicle_attitude": ("q[0]", "q_foo"), "actuator_motors": ("control[0]",),
                     "vehicle_local_position": ("x",)}, "a test")
    msg = str(exc.value)
    assert "\n" not in msg
    assert "vehicle_attitude.q_foo" in msg and "actuator_motors" in msg and "vehicle_local_position" not in msg
    with pytest.raises(LogError, match="vehicle_attitude_setpoint"):
        signals.attitude_setpoint(log)
    with pytest.raises(LogError, match="trajectory_setpoint"):
        signals.position_setpoint(log)
    with pytest.raises(LogError, match="actuator_motors"):
        signals.motors(log)
    with pytest.raises(LogError, match="actuator_armed.armed or vehicle_status.arming_state"):
        armed_segments(log)
    with pytest.raises(LogError, match="vehicle_land_detected"):
        airborne_segments(log)


def test_intervals_hold_each_sample_to_the_next():
    t = np.array([0.0, 1.0, 2.0, 3.0, 5.0])
    on = np.array([False, True, True, False, True])
    segs = intervals_of(t, on, t_end=8.0)
    assert [(s.start, s.end) for s in segs] == [(1.0, 3.0), (5.0, 8.0)]
    assert intervals_of(t, np.zeros(5, dtype=bool), 8.0) == []


def test_window_bounds(tmp_path):
    path = tmp_path / "a.ulg"
    path.write_bytes(ulog_bytes(_topics()))
    log = open_log(path)
    assert log.duration_s == pytest.approx(2.99)
    b = Window(1.5, 100.0).bounds(log)
    assert (b.start, b.end) == (1.5, pytest.approx(2.99))
    with pytest.raises(LogError, match="holds no data"):
        Window(10.0, 20.0).bounds(log)
    with pytest.raises(LogError, match="must be after"):
        Window(3.0, 2.0)
    with pytest.raises(LogError, match="finite"):
        Window(float("nan"), None)


def test_gzip_compressed_logs(tmp_path):
    import gzip

    data = ulog_bytes(_topics())
    path = tmp_path / "a.ulg.gz"
    path.write_bytes(gzip.compress(data))
    assert signals.attitude(open_log(path)).n == 200
    path.write_bytes(gzip.compress(data)[:-30])
    with pytest.raises(LogError, match="gzip file that does not decompress"):
        open_log(path)
