"""The tlog writer: every frame lands, in order, readable by pymavlink; written from its own
thread within the flush period (a reader sees it before close); a writer that is never
closed still leaves what was flushed; close is idempotent and fsyncs."""

import threading
import time

from gcs.link.mavlink_env import mavlink, mavutil
from gcs.link.tlog import TlogWriter


def _heartbeat(seq: int) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    mav.seq = seq % 256
    msg = mavlink.MAVLink_heartbeat_message(2, 12, 0, seq, 4, 3)
    return msg.pack(mav)


def _read(path):
    reader = mavutil.mavlink_connection(str(path))
    out = []
    while (m := reader.recv_match(type="HEARTBEAT")) is not None:
        out.append((m.custom_mode, m._timestamp))
    return out


def test_every_frame_lands_in_order_with_its_stamp(tmp_path):
    path = tmp_path / "a.tlog"
    w = TlogWriter(path)
    for k in range(500):
        w.write(_heartbeat(k), t_unix_s=1_700_000_000.0 + k * 0.01)
    w.close()
    w.close()  # idempotent
    got = _read(path)
    assert [c for c, _ in got] == list(range(500))
    assert abs(got[123][1] - (1_700_000_000.0 + 1.23)) < 1e-6
    assert w.frames == 500


def test_frames_reach_the_file_within_the_flush_period_without_close(tmp_path):
    path = tmp_path / "b.tlog"
    w = TlogWriter(path, flush_period_wall_s=0.05)
    try:
        for k in range(20):
            w.write(_heartbeat(k))
        deadline = time.monotonic() + 5.0  # the period is 0.05 s; 5 s bounds a starved thread
        while len(_read(path)) < 20:
            assert time.monotonic() < deadline, "not written without close"
            time.sleep(0.02)
    finally:
        w.close()


def test_writes_from_another_thread_while_draining_lose_nothing(tmp_path):
    path = tmp_path / "c.tlog"
    w = TlogWriter(path, flush_period_wall_s=0.001)
    n = 20_000

    def produce():
        for k in range(n):
            w.write(_heartbeat(k))

    t = threading.Thread(target=produce)
    t.start()
    t.join()
    w.close()
    assert [c for c, _ in _read(path)] == list(range(n))
