"""Preflight: telemetry rates (SET_MESSAGE_INTERVAL), failsafe parameters against the
mission's policy, and a rate budget for serial radio links.

Three parts, the first two pure (unit-tested with injected values), the last on the link:

- :func:`budget_rates` (in :mod:`gcs.link.rates`, re-exported here): the telemetry and
  setpoint rates that fit a serial link.
- :func:`evaluate_failsafe`: each failsafe parameter (PX4 ``COM_OF_LOSS_T``,
  ``COM_OBL_RC_ACT``, ``NAV_DLL_ACT``, ``COM_DL_LOSS_T``; ArduPilot ``FS_GCS_ENABLE``,
  ``FS_GCS_TIMEOUT``, ``GUID_TIMEOUT``) against a :class:`FailsafePolicy`, as findings.
- :func:`run_preflight`: on the link, for many vehicles at once: set the message intervals,
  read the parameters, and per the policy's :class:`PolicyAction` refuse
  (:class:`PreflightRefused`), warn, or set the wanted values (confirmed by PARAM_VALUE).
  Under SET, a value the vehicle refuses, clamps outside the policy or never confirms stops
  the mission too (:class:`PreflightSetFailed`, naming the parameter, the wanted and the
  read-back value); a clamp that still meets the policy is kept, with a warning.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING

from gcs.errors import UserError
from gcs.link.commands import CommandError, ParamRejected
from gcs.link.mavlink_env import mavlink
from gcs.link.rates import (  # noqa: F401 (re-exported: preflight's public names)
    BITS_PER_BYTE,
    DEFAULT_NEEDS,
    DEFAULT_UTILISATION,
    FRAME_OVERHEAD_B,
    SETPOINT_FLOOR_HZ,
    BudgetError,
    RateBudget,
    StreamNeed,
    budget_rates,
    frame_bytes,
    link_bytes_per_s,
)
from gcs.link.transport import parse_url

if TYPE_CHECKING:
    from gcs.link.link import GroundLink

log = logging.getLogger(__name__)


# ------------------------------------------------------------------ failsafe policy
class PolicyAction(Enum):
    REFUSE = "refuse"  # any violation stops the mission before it starts
    WARN = "warn"  # violations are reported, the mission goes on
    SET = "set"  # violations are corrected by setting the wanted value (then re-checked)


@dataclass(frozen=True)
class ParamRule:
    """One failsafe parameter: allowed values and the value to set when it is not allowed."""

    name: str
    allowed: Callable[[float], bool]
    wanted: float
    meaning: str  # what is allowed, for messages
    param_type: int = mavlink.MAV_PARAM_TYPE_INT32


@dataclass(frozen=True)
class FailsafePolicy:
    """What the mission needs of the vehicles' failsafes (seconds; PX4/ArduPilot codes).

    Defaults suit a swarm without RC, and every path ends on the ground (docs/failsafe.md):

    - offboard loss (no setpoint for COM_OF_LOSS_T ≤ ``offboard_loss_max_s``) → Hold in place
      (PX4 COM_OBL_RC_ACT 5; 4 Land also passes), so a ground station that comes back within
      the link-loss window resumes the mission;
    - GCS link loss (no GCS HEARTBEAT for COM_DL_LOSS_T ≤ ``link_loss_max_s``) → Land where it
      is (PX4 NAV_DLL_ACT 3; ArduPilot FS_GCS_ENABLE 5 within FS_GCS_TIMEOUT). Hold (1) would
      hover until the battery runs out; Return (2) and Brake-or-Land (7, a Brake that holds in
      GUIDED) are refused too: a return flies the whole fleet home at one height.
    """

    action: PolicyAction = PolicyAction.REFUSE
    offboard_loss_max_s: float = 1.0
    link_loss_max_s: float = 10.0
    px4_offboard_loss_actions: tuple[int, ...] = (5, 4)  # first = the one to set
    px4_link_loss_actions: tuple[int, ...] = (3,)  # Land
    ardupilot_gcs_actions: tuple[int, ...] = (5,)  # Land

    def rules(self, autopilot: str) -> tuple[ParamRule, ...]:
        """The rules for ``autopilot`` ("px4" or "ardupilot")."""
        if autopilot == "px4":
            return (
                _within("COM_OF_LOSS_T", self.offboard_loss_max_s, mavlink.MAV_PARAM_TYPE_REAL32),
                _one_of("COM_OBL_RC_ACT", self.px4_offboard_loss_actions),
                _one_of("NAV_DLL_ACT", self.px4_link_loss_actions),  # after COM_DL_LOSS_T
                _within("COM_DL_LOSS_T", self.link_loss_max_s, mavlink.MAV_PARAM_TYPE_INT32),
            )
        if autopilot == "ardupilot":
            return (
                _one_of("FS_GCS_ENABLE", self.ardupilot_gcs_actions),
                _within("FS_GCS_TIMEOUT", self.link_loss_max_s, mavlink.MAV_PARAM_TYPE_REAL32),
                _within("GUID_TIMEOUT", self.offboard_loss_max_s, mavlink.MAV_PARAM_TYPE_REAL32),
            )
        raise ValueError(f"no failsafe rules for autopilot {autopilot!r}")


def _within(name: str, max_s: float, param_type: int) -> ParamRule:
    wanted = max_s if param_type == mavlink.MAV_PARAM_TYPE_REAL32 else float(math.floor(max_s))
    return ParamRule(name, lambda v: 0 < v <= max_s, wanted, f"in (0, {max_s:g}] s", param_type)


#: What the codes the policy allows mean, for the findings (PX4 commander_params.yaml,
#: ArduCopter Parameters.cpp).
CODE_NAMES = {"COM_OBL_RC_ACT": {4: "Land", 5: "Hold"}, "NAV_DLL_ACT": {1: "Hold", 3: "Land"},
              "FS_GCS_ENABLE": {5: "Land", 7: "Brake or Land"}}


def _one_of(name: str, codes: tuple[int, ...]) -> ParamRule:
    allowed = frozenset(codes)
    names = CODE_NAMES.get(name, {})
    labels = ", ".join(f"{c} {names[c]}" for c in sorted(allowed) if c in names)
    return ParamRule(name, lambda v: v in allowed, float(codes[0]),
                     f"one of {sorted(allowed)}" + (f" ({labels})" if labels else ""))


class Verdict(Enum):
    OK = "ok"
    VIOLATION = "violation"
    UNREADABLE = "unreadable"
    CORRECTED = "corrected"


@dataclass(frozen=True)
class Finding:
    sysid: int
    param: str
    value: float | None  # None when it could not be read
    verdict: Verdict
    meaning: str

    def describe(self) -> str:
        shown = "unreadable" if self.value is None else f"{self.value:g}"
        return f"vehicle {self.sysid}: {self.param} = {shown} ({self.verdict.value}; " \
               f"want {self.meaning})"


def evaluate_failsafe(sysid: int, autopilot: str, values: dict[str, float | None],
                      policy: FailsafePolicy) -> list[Finding]:
    """Findings for every rule of ``autopilot``; ``values[name]`` None = could not be read."""
    out = []
    for rule in policy.rules(autopilot):
        value = values.get(rule.name)
        if value is None:
            verdict = Verdict.UNREADABLE
        else:
            verdict = Verdict.OK if rule.allowed(value) else Verdict.VIOLATION
        out.append(Finding(sysid, rule.name, value, verdict, rule.meaning))
    return out


class PreflightRefused(UserError):  # noqa: N818 (reads as the outcome)
    """The vehicles' failsafes do not meet the mission's policy (action = refuse)."""

    def __init__(self, findings: list[Finding]) -> None:
        bad = "; ".join(f.describe() for f in findings)
        super().__init__(f"preflight refused: {bad} (fix the parameters, or run with "
                         "--failsafe set / --failsafe warn)")
        self.findings = findings


@dataclass(frozen=True)
class SetFailure:
    """A failsafe parameter ``--failsafe set`` could not bring within the policy."""

    sysid: int
    param: str
    wanted: float
    read_back: float | None  # what the vehicle confirmed; None when it never answered
    reason: str

    def describe(self) -> str:
        got = "no confirmed value" if self.read_back is None else f"reads {self.read_back:g}"
        return f"vehicle {self.sysid}: {self.param} wanted {self.wanted:g}, {got} ({self.reason})"


class PreflightSetFailed(UserError):  # noqa: N818 (reads as the outcome)
    """``--failsafe set``: a parameter set failed, or the vehicle kept a value outside policy."""

    def __init__(self, failures: list[SetFailure]) -> None:
        bad = "; ".join(f.describe() for f in failures)
        super().__init__(f"preflight refused: --failsafe set could not set {bad} (set them on "
                         "the vehicle, or run with --failsafe warn)")
        self.failures = failures


@dataclass
class PreflightReport:
    """What preflight did: the budget per link, failed rate requests, failsafe findings."""

    budgets: dict[str, RateBudget] = field(default_factory=dict)
    rate_failures: list[str] = field(default_factory=list)
    findings: list[Finding] = field(default_factory=list)
    set_failures: list[SetFailure] = field(default_factory=list)

    @property
    def problems(self) -> list[Finding]:
        return [f for f in self.findings if f.verdict in (Verdict.VIOLATION, Verdict.UNREADABLE)]

    def lines(self) -> list[str]:
        out = [f"rates on {url}: {b.describe()}" for url, b in self.budgets.items()]
        out += [f"rate request failed: {r}" for r in self.rate_failures]
        out += [f.describe() for f in self.findings if f.verdict is not Verdict.OK]
        return out


# ------------------------------------------------------------------ on the link
def budgets_for(vehicles_per_link: dict[str, int], setpoint_hz: float,
                needs: tuple[StreamNeed, ...] = DEFAULT_NEEDS) -> dict[str, RateBudget]:
    """One budget per link URL (serial links by the baud in the URL), before connecting: the
    caller can start the stream at the lowest setpoint rate the budgets allow."""
    return {url: budget_rates(needs, setpoint_hz, n, parse_url(url).baud or None)
            for url, n in vehicles_per_link.items()}


def plan_budgets(link: GroundLink, sysids: list[int],
                 needs: tuple[StreamNeed, ...] = DEFAULT_NEEDS) -> dict[str, RateBudget]:
    """One budget per link the vehicles speak on, at the link's stream rate."""
    counts: dict[str, int] = {}
    for sysid in sysids:
        route = link.network.route(sysid)
        if route is not None:
            counts[route.transport.spec.url] = counts.get(route.transport.spec.url, 0) + 1
    return budgets_for(counts, link.stream.rate_hz, needs)


async def run_preflight(link: GroundLink, sysids: list[int], policy: FailsafePolicy,
                        needs: tuple[StreamNeed, ...] = DEFAULT_NEEDS,
                        budgets: dict[str, RateBudget] | None = None) -> PreflightReport:
    """Rates, then failsafes, on every vehicle concurrently. ``budgets`` (from
    :func:`budgets_for`) default to :func:`plan_budgets`. Raises :class:`PreflightRefused`
    (action REFUSE) or :class:`BudgetError`; otherwise returns the report."""
    report = PreflightReport(budgets=budgets or plan_budgets(link, sysids, needs))
    url_of = {s: r.transport.spec.url for s in sysids if (r := link.network.route(s))}
    for url, budget in report.budgets.items():
        if budget.setpoint_hz < link.stream.rate_hz:
            log.warning("%s: setpoint stream %.1f Hz does not fit; the budget allows %.1f Hz",
                        url, link.stream.rate_hz, budget.setpoint_hz)

    async def one(sysid: int) -> None:
        budget = report.budgets.get(url_of.get(sysid, ""))
        if budget is not None:
            await _set_rates(link, sysid, budget, report)
        await _check_failsafe(link, sysid, policy, report)

    await asyncio.gather(*(one(s) for s in sysids))
    report.findings.sort(key=lambda f: (f.sysid, f.param))
    if policy.action is PolicyAction.REFUSE and report.problems:
        raise PreflightRefused(report.problems)
    if report.set_failures:
        raise PreflightSetFailed(sorted(report.set_failures, key=lambda f: (f.sysid, f.param)))
    for line in report.lines():
        log.info("preflight: %s", line)
    for problem in report.problems:
        log.warning("preflight: %s", problem.describe())
    # Every vehicle has spoken by now, so every peer is known: a GCS HEARTBEAT now reaches all
    # of them before the next command (PX4 refuses to arm with NAV_DLL_ACT set until it has
    # heard its ground station; the periodic heartbeat could be up to a second away).
    link.network.send_heartbeat()
    return report


async def _set_rates(link: GroundLink, sysid: int, budget: RateBudget,
                     report: PreflightReport) -> None:
    vehicle = link.vehicle(sysid)
    for msg_id, rate in budget.rates_hz.items():
        try:
            await vehicle.set_message_interval(msg_id, rate)
        except CommandError as exc:
            report.rate_failures.append(f"vehicle {sysid}: {mavlink.mavlink_map[msg_id].msgname} "
                                        f"{rate:.1f} Hz: {exc}")


async def _check_failsafe(link: GroundLink, sysid: int, policy: FailsafePolicy,
                          report: PreflightReport) -> None:
    vehicle = link.vehicle(sysid)
    autopilot = vehicle.profile.name
    rules = {r.name: r for r in policy.rules(autopilot)}
    values: dict[str, float | None] = {}
    for name in rules:
        try:
            values[name] = (await vehicle.param_read(name)).value
        except CommandError:
            values[name] = None
    findings = evaluate_failsafe(sysid, autopilot, values, policy)
    if policy.action is PolicyAction.SET:
        fixed = []
        for f in findings:
            if f.verdict is not Verdict.VIOLATION:
                fixed.append(f)
                continue
            fixed.append(await _set_param(vehicle, rules[f.param], f, report))
        findings = fixed
    report.findings.extend(findings)


async def _set_param(vehicle, rule: ParamRule, found: Finding,
                     report: PreflightReport) -> Finding:
    """Set ``rule.wanted``; the finding of the read-back. A set that fails, or a read-back
    outside the policy, is also a :class:`SetFailure` in ``report`` (preflight refuses)."""
    sysid = found.sysid
    meaning = f"{found.meaning}; was {found.value:g}"
    try:
        got = (await vehicle.param_set(rule.name, rule.wanted)).value
    except ParamRejected as exc:  # the vehicle confirmed another value: refused or clamped
        got = exc.actual
        if rule.allowed(got):
            log.warning("vehicle %d: %s set to %g reads %g (clamped by the vehicle; within "
                        "the policy: %s)", sysid, rule.name, rule.wanted, got, rule.meaning)
            return Finding(sysid, found.param, got, Verdict.CORRECTED, meaning)
        reason = "refused or clamped by the vehicle"
    except CommandError as exc:  # never confirmed (timeout)
        report.set_failures.append(SetFailure(sysid, rule.name, rule.wanted, None, str(exc)))
        return found
    else:
        if rule.allowed(got):
            return Finding(sysid, found.param, got, Verdict.CORRECTED, meaning)
        reason = f"the policy wants {rule.meaning}"
    report.set_failures.append(SetFailure(sysid, rule.name, rule.wanted, got, reason))
    return Finding(sysid, found.param, got, Verdict.VIOLATION, meaning)
