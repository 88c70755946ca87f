"""The `gcs` command: one entry point, subcommands registered in two tables.

Each subcommand is a module with ``add_arguments(parser)`` and ``run(args) -> int``.
Modules are imported only when their subcommand runs, so ``gcs --help`` stays fast and
a broken optional dependency of one benchmark does not break the others.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from gcs.errors import UserError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "check": ("gcs.config.command", "validate scenario files and print a summary of each"),
    "plan": ("gcs.commands.plan", "plan one vehicle's global path: JSON + 3D/top-view PNG"),
    "fly": ("gcs.commands.fly", "fly a scenario: planned mission through workers, or straight "
                                "legs (JSON summary)"),
    "monitor": ("gcs.commands.monitor", "live table of the vehicles on MAVLink links"),
    "plan-mission": ("gcs.commands.plan_mission", "plan + verify all vehicles' whole mission"),
    "worker": ("gcs.commands.worker", "local-planning worker (MPC + APF) for some vehicles"),
    "router": ("gcs.commands.router", "Zenoh router for the swarm bus across machines"),
}

# `gcs bench NAME` -> (module, one-line help). Benchmarks print JSON on stdout.
BENCHES: dict[str, tuple[str, str]] = {
    "astar": ("gcs.bench.astar", "grid A* vs networkx/pathfinding3d, scaling, smoothing"),
    "sim": ("gcs.bench.sim", "physics/control step cost, single and batched; real-time capacity"),
    "mpc": ("gcs.bench.mpc", "local planning step (planes+APF+OSQP MPC) vs cvxpy peers"),
    "global": ("gcs.bench.global_planning", "Table I (A*, RRT*, M-RRT*...) and Fig 9 sweep"),
    "multi": ("gcs.bench.multi", "multi-vehicle SIPP vs space-time A*: 27–200 vehicles, forests"),
    "fleet": ("gcs.bench.fleet", "sim-fleet real-time capacity: process per vehicle vs batched"),
    "link": ("gcs.bench.link", "100 sim vehicles: GCS CPU, setpoint jitter, latency vs pymavlink"),
    "bus": ("gcs.bench.bus", "100 vehicles x 30 Hz state fan-in over Zenoh vs raw UDP"),
    "faults": ("gcs.bench.faults", "fault matrix on hello4: outcome, flown ratio, completion, "
                                   "recovery time vs a no-fault baseline"),
    "barrier": ("gcs.bench.barrier", "safety filter QP for 27/100 vehicles vs Clarabel, same QP"),
}


def _add_table(sub: argparse._SubParsersAction, table: dict[str, tuple[str, str]]) -> None:
    for name, (module, help_text) in sorted(table.items()):
        parser = sub.add_parser(name, help=help_text, description=help_text)
        parser.set_defaults(_module=module)
        parser.set_defaults(_parser=parser)
        # Arguments are added lazily below, once we know which subcommand runs.


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gcs", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_table(sub, COMMANDS)
    bench = sub.add_parser("bench", help="benchmarks (JSON on stdout)")
    bench_sub = bench.add_subparsers(dest="bench", required=True, metavar="BENCH")
    _add_table(bench_sub, BENCHES)
    # Let the chosen module add its own arguments before the real parse.
    chosen = _chosen_module(argv)
    if chosen is not None:
        module_name, subparser = chosen(sub, bench_sub)
        importlib.import_module(module_name).add_arguments(subparser)
    return parser


def _words(argv: list[str]) -> list[str]:
    """The command line's words that are not options (the command comes first)."""
    return [a for a in argv if not a.startswith("-")]


def _chosen_module(argv: list[str]):
    words = _words(argv)
    if not words:
        return None
    if words[0] == "bench" and len(words) > 1 and words[1] in BENCHES:
        name = words[1]
        return lambda sub, bench_sub: (BENCHES[name][0], bench_sub.choices[name])
    if words[0] in COMMANDS:
        name = words[0]
        return lambda sub, bench_sub: (COMMANDS[name][0], sub.choices[name])
    return None


def main(argv: list[str] | None = None) -> int:
    from_shell = argv is None
    argv = sys.argv[1:] if argv is None else argv
    if from_shell and _words(argv)[:1] == ["fly"] and not {"-h", "--help"} & set(argv):
        # Before any heavy import: the launcher only waits (gcs/runtime/session.py: why).
        from gcs.runtime.session import run_in_own_session

        code = run_in_own_session(argv)
        if code is not None:
            return code
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    module = importlib.import_module(args._module)
    try:
        return int(module.run(args) or 0)
    except UserError as exc:
        print(f"gcs: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
