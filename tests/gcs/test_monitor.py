"""gcs monitor: table rendering and in-place frames (pure), and the command against a real
sim-vehicle process that is killed mid-run (the row turns LOST). Budget: ~8 s."""

import math
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs.commands.monitor import (
    CLEAR_BELOW,
    HEADER,
    HOME,
    MonitorRow,
    frame,
    parse_instances,
    render_table,
)
from gcs.errors import UserError
from tests.gcs.link_testing import LOSS_REPORTED_WITHIN_S, LOST_AFTER_S

BIN = Path(sys.executable).parent


def row(sysid, **kw):
    base = dict(autopilot="px4", mode="OFFBOARD", armed=True, landed="in_air",
                pos_ned_m=(1.234, -5.0, -3.0), rate_hz=61.0, last_heard_s=0.04, lost=False)
    base.update(kw)
    return MonitorRow(sysid, **base)


def test_table_has_one_aligned_line_per_vehicle_sorted_by_sysid():
    text = render_table([row(12), row(3, armed=False, lost=True, pos_ned_m=(math.nan,) * 3)],
                        "title")
    lines = text.splitlines()
    assert lines[0] == "title"
    assert lines[1] == HEADER
    assert [int(line.split()[0]) for line in lines[2:]] == [3, 12]
    assert {len(line) for line in lines[1:]} == {len(HEADER)}  # columns line up
    assert lines[3].split()[3:9] == ["yes", "in_air", "1.23", "-5.00", "-3.00", "61.0"]
    assert lines[2].split()[-1] == "LOST"
    assert lines[2].split()[5:8] == ["-", "-", "-"]  # unknown position, no NaN printed
    assert "no vehicle heard" in render_table([], "t")


def test_frames_redraw_in_place_or_append_plain():
    first = frame("a\nb", first=True, plain=False)
    again = frame("a\nb", first=False, plain=False)
    assert first.startswith(HOME + "\x1b[2J")
    assert again.startswith(HOME)
    assert "\x1b[2J" not in again
    assert again.endswith(CLEAR_BELOW)
    assert frame("a\nb", first=True, plain=True) == "a\nb\n\n"


def test_instances_ranges():
    assert parse_instances("3") == [3]
    assert parse_instances("10-12") == [10, 11, 12]
    for bad in ("x", "4-2", "-1"):
        with pytest.raises(UserError, match="--instances"):
            parse_instances(bad)


@pytest.mark.integration
def test_monitor_shows_a_real_vehicle_then_reports_it_lost(instances):
    instance = instances.take(1)  # its default ports: this run's own
    period_s = 0.25
    mon = subprocess.Popen([str(BIN / "gcs"), "monitor", "--instances", str(instance), "--plain",
                            "--period", str(period_s)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sim = None
    lines: list[str] = []

    def read_until(pred, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if select.select([mon.stdout], [], [], 0.2)[0]:
                line = mon.stdout.readline()
                lines.append(line)
                if pred(line):
                    return line.split()
        raise AssertionError("monitor output: " + "".join(lines)[-1500:])

    def vehicle_row(line):
        return line.split()[:1] == [str(instance + 1)]

    try:
        read_until(lambda line: line.startswith("gcs monitor"), 20)  # listening now
        sim = subprocess.Popen([str(BIN / "sim-vehicle"), "--instance", str(instance), "--home-ned",
                                "1,2,0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        read_until(vehicle_row, 10)
        first = read_until(vehicle_row, 5)  # a second row: the rate has a window behind it
        sim.send_signal(signal.SIGKILL)
        # Lost after 3 s of silence (+ check period + stated slack); a row every period.
        lost_by_s = LOSS_REPORTED_WITHIN_S + period_s
        last = read_until(lambda line: vehicle_row(line) and line.split()[-1] == "LOST",
                          lost_by_s)
    finally:
        for p in (sim, mon):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert first[1:5] == ["px4", "AUTO.LOITER", "no", "on_ground"]
    assert [float(v) for v in first[5:8]] == pytest.approx([1.0, 2.0, 0.0], abs=0.05)
    assert float(first[8]) > 10.0  # messages per second
    assert first[-1] == "ok"
    silent_s = float(last[-2].rstrip("s"))  # printed to 0.1 s
    assert LOST_AFTER_S <= silent_s <= lost_by_s + 0.05
    assert "\x1b[" not in "".join(lines)  # --plain: no escapes
