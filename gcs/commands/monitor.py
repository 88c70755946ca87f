"""``gcs monitor [URL ...]``: a live table of every vehicle heard on the given links.

Columns: sysid, autopilot, mode, armed, landed state, position (m, the vehicle's own local NED
frame as it reports it: the monitor converts no frames), message rate
(Hz, all messages), last heard (s ago) and link state (ok / LOST). The table is redrawn in
place with plain ANSI escapes (cursor home, clear to end); ``--plain`` appends each frame
instead (for logs and pipes). The monitor only listens and sends the ground-station
HEARTBEAT; it commands nothing.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import sys
from dataclasses import dataclass

from gcs.errors import UserError
from gcs.link import GroundLink, LinkConfig, sitl_api_url
from gcs.link.quality import LiveState

HOME = "\x1b[H"
CLEAR_BELOW = "\x1b[J"
CLEAR_SCREEN = "\x1b[2J"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("urls", nargs="*", metavar="URL",
                   help="links to listen on (default udpin:0.0.0.0:14550), e.g. "
                        "udpin:127.0.0.1:14540 or /dev/ttyUSB0:57600")
    p.add_argument("--instances", default=None, metavar="A-B",
                   help="also listen on the API ports of sim/SITL instances A..B "
                        "(14540+i, 20000+i above 9)")
    p.add_argument("--period", type=float, default=0.5, help="refresh period [s]")
    p.add_argument("--duration", type=float, default=None,
                   help="stop after this many seconds (default: until Ctrl-C)")
    p.add_argument("--plain", action="store_true", help="append frames, no ANSI escapes")


@dataclass(frozen=True)
class MonitorRow:
    sysid: int
    autopilot: str
    mode: str
    armed: bool
    landed: str
    pos_ned_m: tuple[float, float, float]
    rate_hz: float
    last_heard_s: float  # seconds since the latest message
    lost: bool


HEADER = (f"{'sysid':>5}  {'autopilot':<9}  {'mode':<13}  {'armed':<5}  {'landed':<9}  "
          f"{'north':>7}  {'east':>7}  {'down':>7}  {'rate Hz':>7}  {'heard':>7}  link")


def _num(x: float, width: int = 7, digits: int = 2) -> str:
    return f"{x:>{width}.{digits}f}" if math.isfinite(x) else f"{'-':>{width}}"


def render_row(r: MonitorRow) -> str:
    n, e, d = r.pos_ned_m
    return (f"{r.sysid:>5}  {r.autopilot:<9.9}  {r.mode:<13.13}  {'yes' if r.armed else 'no':<5}"
            f"  {r.landed:<9.9}  {_num(n)}  {_num(e)}  {_num(d)}  {_num(r.rate_hz, 7, 1)}  "
            f"{_num(r.last_heard_s, 6, 1)}s  {'LOST' if r.lost else 'ok':<4}")


def render_table(rows: list[MonitorRow], title: str) -> str:
    """The whole frame as text (no escapes): a title, the header, one line per vehicle."""
    lines = [title, HEADER, *(render_row(r) for r in sorted(rows, key=lambda r: r.sysid))]
    if not rows:
        lines.append("  (no vehicle heard yet)")
    return "\n".join(lines)


def frame(text: str, first: bool, plain: bool) -> str:
    """``text`` wrapped for in-place redraw (or as is, plus a blank line, when ``plain``)."""
    if plain:
        return text + "\n\n"
    lead = HOME + CLEAR_SCREEN if first else HOME
    return lead + text.replace("\n", "\x1b[K\n") + "\x1b[K\n" + CLEAR_BELOW


def rows_from_link(link: GroundLink) -> list[MonitorRow]:
    rows = []
    now_mono = link.network.monotonic()
    for sysid in link.vehicles():
        snap = link.telemetry.snapshot(sysid)
        route = link.network.route(sysid)
        if route is None:
            continue
        pos = (math.nan,) * 3 if snap is None else tuple(float(v) for v in snap.pos_ned_m)
        rows.append(MonitorRow(
            sysid, link.profile(sysid).name, snap.mode if snap else "", bool(snap and snap.armed),
            snap.landed.name.lower() if snap else "", pos, route.rate.rate_hz,
            now_mono - route.liveness.last_heard_s, route.liveness.state is LiveState.LOST))
    return rows


def parse_instances(text: str) -> list[int]:
    first, sep, last = text.partition("-")
    try:
        a = int(first)
        b = int(last) if sep else a
    except ValueError:
        raise UserError(f"--instances {text!r}: expected A or A-B (integers)") from None
    if a < 0 or b < a or b - a > 255:
        raise UserError(f"--instances {text!r}: need 0 ≤ A ≤ B and at most 256 instances")
    return list(range(a, b + 1))


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.period) and args.period > 0):
        raise UserError(f"--period {args.period!r}: must be > 0 seconds")
    urls = list(args.urls)
    if args.instances:
        urls += [sitl_api_url(i) for i in parse_instances(args.instances)]
    urls = urls or ["udpin:0.0.0.0:14550"]
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(_monitor(tuple(dict.fromkeys(urls)), args))
    return 0


async def _monitor(urls: tuple[str, ...], args: argparse.Namespace) -> None:
    loop = asyncio.get_running_loop()
    title_links = ", ".join(urls) if len(urls) <= 3 else f"{urls[0]} … ({len(urls)} links)"
    async with GroundLink(LinkConfig(connections=urls)) as link:
        start = loop.time()
        first = True
        while True:
            elapsed = loop.time() - start
            text = render_table(rows_from_link(link),
                                f"gcs monitor — {title_links} — {elapsed:5.1f} s")
            sys.stdout.write(frame(text, first, args.plain))
            sys.stdout.flush()
            first = False
            if args.duration is not None and elapsed >= args.duration:
                return
            await asyncio.sleep(args.period)
