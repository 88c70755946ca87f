"""``gcs bench faults --json``: the fault matrix on a scenario (default hello4), one ``gcs fly``
per case, each with its own free instances and run directory.

Cases (``--cases`` picks some): ``baseline`` (no fault: the peer every other case is compared
with, in the same run), ``kill_worker``, ``stop_worker_3s``, ``kill_vehicle_process`` (one
vehicle per sim process), ``silence_vehicle_5s``, ``drop_20pct``, ``stall_gcs_0.5s``. For each:
the exit code and status, the flown separation and contact ratios (from the summary, which
the tests hold to the tlog judge within 0.05), whether every phase completed, the worker
failovers and their latency, the lost vehicles, the faults as applied, and the wall time as a
ratio to the baseline's. Times in the fault files are shared seconds after the mission start
(takeoff); ``--at-s`` moves them.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from gcs.errors import UserError

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_SCENARIO = ROOT / "scenarios" / "hello4.toml"
TIMEOUT_WALL_S = 300.0
BLOCK = 6  # instances per case


def _cases(at_s: float, vehicle: int) -> dict[str, tuple[str, list[str]]]:
    """name -> (fault TOML, extra gcs fly options); ``vehicle`` is the faulted sysid."""
    f = f"[[fault]]\nat_s = {at_s}\n"
    return {
        "baseline": ("", []),
        "kill_worker": (f + 'kind = "kill_worker"\nworker = 0\n', []),
        "stop_worker_3s": (f + 'kind = "stop_worker"\nworker = 0\n'
                           f"[[fault]]\nat_s = {at_s + 3.0}\n"
                           'kind = "continue_worker"\nworker = 0\n', []),
        "kill_vehicle_process": (f + f'kind = "kill_vehicle_process"\nvehicle = {vehicle}\n',
                                 ["--per-process", "1"]),
        "silence_vehicle_5s": (f + f'kind = "silence_vehicle"\nvehicle = {vehicle}\n'
                               "duration_s = 5.0\n", []),
        "drop_20pct": (f + f'kind = "drop_packets"\nvehicle = {vehicle}\nshare = 0.2\n'
                       "duration_s = 600.0\n", []),
        "stall_gcs_0.5s": (f + 'kind = "stall_gcs"\nduration_s = 0.5\n', []),
    }


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the JSON report (always JSON)")
    p.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    p.add_argument("--cases", default=None,
                   help="comma-separated case names (default: all): "
                        + ", ".join(_cases(0.0, 1)))
    p.add_argument("--at-s", type=float, default=12.0,
                   help="shared seconds after the mission start when the faults begin")
    p.add_argument("--first-instance", type=int, default=100,
                   help="instances used by the first case; each case takes the next block of "
                        f"{BLOCK} (sysid = instance + 1 must stay ≤ 254)")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON here")


def _scenario_copy(src: Path, dst_dir: Path, first_instance: int) -> Path:
    text = src.read_text(encoding="utf-8")
    if "first_instance = " not in text:
        raise UserError(f"{src}: the fault bench needs fleet.link.first_instance in the file")
    text = re.sub(r"first_instance = \d+", f"first_instance = {first_instance}", text)
    path = dst_dir / src.name
    path.write_text(text, encoding="utf-8")
    patterns = src.parent / "patterns"
    if patterns.is_dir():
        (dst_dir / "patterns").mkdir(exist_ok=True)
        for f in patterns.iterdir():
            (dst_dir / "patterns" / f.name).write_bytes(f.read_bytes())
    return path


def run_case(name: str, faults_toml: str, extra: list[str], scenario: Path,
             first_instance: int, work: Path) -> dict:
    case_dir = work / name
    case_dir.mkdir()
    path = _scenario_copy(scenario, case_dir, first_instance)
    cmd = [str(Path(sys.executable).with_name("gcs")), "fly", str(path), "--run-dir",
           str(case_dir / "run"), *extra]
    if faults_toml:
        (case_dir / "faults.toml").write_text(faults_toml, encoding="utf-8")
        cmd += ["--faults", str(case_dir / "faults.toml")]
    t0 = time.monotonic()
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_WALL_S,
                              cwd=case_dir)
    except subprocess.TimeoutExpired:
        return {"case": name, "exit_code": None, "status": "bench_timeout",
                "wall_s": TIMEOUT_WALL_S}
    wall = time.monotonic() - t0
    lines = done.stdout.strip().splitlines()
    try:
        summary = json.loads(lines[-1]) if lines else {}
    except ValueError:
        summary = {}
    flown = summary.get("flown") or {}
    planned = summary.get("planned") or {}
    failovers = planned.get("failovers") or []
    phases = [p.get("kind") for p in summary.get("phases", [])]
    return {"case": name, "exit_code": done.returncode, "status": summary.get("status"),
            "problems": summary.get("problems"),
            "flown_separation_ratio": flown.get("min_separation_ratio"),
            "flown_contact_ratio": flown.get("min_contact_ratio"),
            "completed": bool(phases) and phases[-1] == "land" and summary.get("landed"),
            "phases": phases, "lost_vehicles": summary.get("lost_vehicles"),
            "failovers": failovers,
            "recover_s": max((f.get("latency_s", 0.0) for f in failovers), default=None),
            "fleet_guidance": planned.get("fleet_guidance"),
            "setpoints_from_workers": planned.get("setpoints_from_workers"),
            "faults": summary.get("faults"), "wall_s": round(wall, 2),
            "stderr_tail": done.stderr.strip().splitlines()[-3:] if done.returncode else []}


def run(args: argparse.Namespace) -> int:
    names = list(_cases(0.0, 1)) if args.cases is None else [c.strip() for c in
                                                              args.cases.split(",")]
    for n in names:
        if n not in _cases(0.0, 1):
            raise UserError(f"--cases {n!r}: one of {', '.join(_cases(0.0, 1))}")
    if "baseline" not in names:
        names.insert(0, "baseline")  # the peer of every ratio
    last = args.first_instance + BLOCK * len(names)
    if args.first_instance < 0 or last > 253:
        raise UserError(f"--first-instance {args.first_instance}: {len(names)} cases need "
                        f"instances up to {last}, sysids up to {last + 1} (≤ 254)")
    results = []
    with tempfile.TemporaryDirectory(prefix="gcs-bench-faults-") as tmp:
        for k, n in enumerate(names):
            first = args.first_instance + BLOCK * k
            toml, extra = _cases(args.at_s, first + 2)[n]  # the second vehicle (sysid)
            results.append(run_case(n, toml, extra, args.scenario, first, Path(tmp)))
    base = next(r for r in results if r["case"] == "baseline")
    for r in results:
        r["wall_ratio_to_baseline"] = (round(r["wall_s"] / base["wall_s"], 3)
                                       if base.get("wall_s") else None)
    report = {"bench": "faults", "scenario": str(args.scenario), "at_s": args.at_s,
              "cases": results}
    text = json.dumps(report, indent=1)
    if args.out is not None:
        args.out.write_text(text + "\n", encoding="utf-8")
    print(text)
    return 0
