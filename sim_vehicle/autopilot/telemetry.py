"""Which messages are due when: per-message intervals on simulated time.

Default rates are PX4's ``mavlink start -m onboard`` (the API/offboard link,
``src/modules/mavlink/mavlink_main.cpp``) or ``-m normal`` (a GCS link); SET_MESSAGE_INTERVAL
changes one (interval in µs; -1 stops it; 0 restores the default; above 2³¹−1 µs, which
MESSAGE_INTERVAL's int32 cannot report, it is refused). A stream that falls behind
(the process was late) sends once and continues from now, it does not burst.

The scheduler keeps the streams in a heap ordered by next due time, so a tick looks only at
the streams that are due (a few of ~14), not at every stream.
"""

from __future__ import annotations

import enum
import heapq
import math

from sim_vehicle.autopilot.mav import mavlink
from sim_vehicle.autopilot.messages import BUILDERS

M = mavlink


class LinkMode(enum.Enum):
    """PX4 MAVLink instance mode, choosing the default stream rates."""

    ONBOARD = "onboard"
    NORMAL = "normal"


# Rates in Hz of simulated time.
DEFAULT_RATES_HZ: dict[LinkMode, dict[int, float]] = {
    LinkMode.ONBOARD: {
        M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
        M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
        M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
        M.MAVLINK_MSG_ID_ATTITUDE: 100.0,
        M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
        M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
        M.MAVLINK_MSG_ID_ALTITUDE: 10.0,
        M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
        M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 1.0,
        M.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    },
    LinkMode.NORMAL: {
        M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
        M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
        M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
        M.MAVLINK_MSG_ID_ATTITUDE: 15.0,
        M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
        M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 1.5,
        M.MAVLINK_MSG_ID_ALTITUDE: 1.0,
        M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
        M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.1,
        M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    },
}

INT32_MAX = 2**31 - 1  # MESSAGE_INTERVAL.interval_us is an int32

# Message ids that can only be requested once (REQUEST_MESSAGE), never streamed.
REQUEST_ONLY = frozenset({M.MAVLINK_MSG_ID_AUTOPILOT_VERSION})


class TelemetryScheduler:
    """Per-message interval [s] (None = off) and next due time, all on simulated time."""

    def __init__(self, mode: LinkMode, t0_s: float) -> None:
        self._defaults = {mid: 1.0 / hz for mid, hz in DEFAULT_RATES_HZ[mode].items()}
        self._interval: dict[int, float | None] = dict(self._defaults)
        # (next due time, message id, generation); an entry whose generation is not the
        # message's current one was superseded by SET_MESSAGE_INTERVAL and is dropped.
        self._heap: list[tuple[float, int, int]] = [(t0_s, mid, 0) for mid in self._interval]
        heapq.heapify(self._heap)
        self._generation: dict[int, int] = dict.fromkeys(self._interval, 0)

    def can_stream(self, msg_id: int) -> bool:
        return msg_id in BUILDERS and msg_id not in REQUEST_ONLY

    def interval_s(self, msg_id: int) -> float | None:
        return self._interval.get(msg_id)

    def set_interval_us(self, msg_id: int, interval_us: float, t_s: float) -> bool:
        """SET_MESSAGE_INTERVAL; False when the message cannot be streamed or the value is bad."""
        if (not self.can_stream(msg_id) or not math.isfinite(interval_us)
                or interval_us > INT32_MAX):
            return False  # an interval MESSAGE_INTERVAL could not report is refused
        if interval_us < 0:
            interval = None
        elif interval_us == 0:
            interval = self._defaults.get(msg_id)
        else:
            interval = interval_us * 1e-6
        self._interval[msg_id] = interval
        generation = self._generation.get(msg_id, 0) + 1
        self._generation[msg_id] = generation
        if interval is not None:
            heapq.heappush(self._heap, (t_s, msg_id, generation))
        return True

    def due(self, t_s: float) -> list[int]:
        """Ids to send now; advances each stream's next time."""
        heap = self._heap
        out: list[int] = []
        while heap and heap[0][0] <= t_s:
            when, mid, generation = heapq.heappop(heap)
            interval = self._interval[mid]
            if generation != self._generation[mid] or interval is None:
                continue
            out.append(mid)
            nxt = when + interval
            heapq.heappush(heap, (nxt if nxt > t_s else t_s + interval, mid, generation))
        return out
