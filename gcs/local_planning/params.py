"""Declared tuning parameters of the local planner (MPC of eq.11, APF of eq.12/13), with defaults.

Every number the MPC and the potential field use lives here, with its unit, so docs/control.md
can list them and a scenario can override them. Validation raises :class:`LocalPlanningParamError`
naming the field and the value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import Enum

from gcs.errors import UserError

GRAVITY_M_S2 = 9.80665


class LocalPlanningParamError(UserError):
    """A local-planning parameter is out of range (names the field and the value)."""


class ApfForm(Enum):
    """Which eq.13 variant the potential field uses."""

    PAPER = "paper"  # V_dir unnormalised: |U_att| = I·dis³, |U_rep| = I·(1/dis − dis/ran²)
    # V_dir a unit vector: |U_att| = I·dis², |U_rep| = I·(1/dis² − 1/ran²)
    NORMALISED = "normalised"


def _check_positive(obj: object, names: tuple[str, ...], allow_zero: bool = False) -> None:
    for name in names:
        value = getattr(obj, name)
        ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
        if not ok:
            bound = "≥ 0" if allow_zero else "> 0"
            raise LocalPlanningParamError(
                f"{type(obj).__name__}.{name} must be a finite number {bound}, got {value!r}"
            )


@dataclass(frozen=True)
class MpcParams:
    """MPC (eq.11) on the 3D double integrator. Units in the field names; NED throughout."""

    horizon_steps: int = 20  # N
    dt_s: float = 0.1  # prediction step
    q_pos: float = 10.0  # Q weight on position error, per axis (1/m²)
    q_vel: float = 1.0  # Q weight on velocity error (s²/m²)
    r_acc: float = 0.5  # R weight on acceleration (s⁴/m²)
    # Terminal weight: 0 = the DARE solution of (A, B, Q, R) (infinite-horizon cost-to-go);
    # > 0 = that multiple of Q.
    terminal_q_multiple: float = 0.0
    tilt_max_rad: float = math.radians(35.0)  # a_xy ≤ g·tan(tilt)
    acc_up_max_m_s2: float = 4.0  # upwards (−z NED) acceleration bound
    acc_down_max_m_s2: float = 3.0  # downwards (+z NED) acceleration bound
    vel_xy_max_m_s: float = 3.0
    vel_up_max_m_s: float = 2.0
    vel_down_max_m_s: float = 1.5
    max_planes_per_step: int = 4  # fixed sparsity: this many plane rows per predicted step
    plane_range_m: float = 6.0  # obstacles/neighbours farther than this (all steps) get no plane
    obstacle_margin_m: float = 0.3  # added to obstacle radius + vehicle radius
    neighbour_margin_m: float = 0.1  # added to the separation spec between vehicles
    # Keep a plane's previous normal (offset recomputed, still exact) while it turns less than
    # this: changing normals changes OSQP's matrix and costs a refactorisation. 0 = always.
    normal_update_deg: float = 3.0
    slack_linear_weight: float = 1.0e5  # per metre of the worst violation (exact penalty)
    slack_quadratic_weight: float = 1.0e4  # per metre² of the worst violation
    eps_abs: float = 1e-3  # OSQP tolerances (m/s² scale: 1e-3 is far below what a vehicle tracks)
    eps_rel: float = 1e-3
    max_iter: int = 400  # OSQP iteration bound (the loop never runs unbounded)

    def __post_init__(self) -> None:
        for name in ("horizon_steps", "max_planes_per_step", "max_iter"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise LocalPlanningParamError(
                    f"MpcParams.{name} must be an integer ≥ 1, got {value!r}"
                )
        _check_positive(self, (
            "dt_s", "q_pos", "r_acc", "acc_up_max_m_s2", "acc_down_max_m_s2", "vel_xy_max_m_s",
            "vel_up_max_m_s", "vel_down_max_m_s", "plane_range_m", "slack_linear_weight",
            "slack_quadratic_weight", "eps_abs",
        ))
        _check_positive(self, (
            "q_vel", "terminal_q_multiple", "normal_update_deg", "obstacle_margin_m",
            "neighbour_margin_m", "eps_rel",
        ), allow_zero=True)
        if not 0 < self.tilt_max_rad < math.radians(80):
            raise LocalPlanningParamError(
                f"MpcParams.tilt_max_rad must be in (0, 80°), got {self.tilt_max_rad!r}"
            )

    @property
    def acc_xy_max_m_s2(self) -> float:
        """Horizontal acceleration bound from the tilt limit: g·tan(tilt_max)."""
        return GRAVITY_M_S2 * math.tan(self.tilt_max_rad)

    @property
    def horizon_s(self) -> float:
        return self.horizon_steps * self.dt_s


@dataclass(frozen=True)
class ApfParams:
    """Artificial potential field (eq.12/13) and how it is blended into the MPC."""

    enabled: bool = True
    form: ApfForm = ApfForm.NORMALISED
    # Repulsion from obstacles (closest point on each, eq.12 "repel"); dis measured from the
    # closest surface point to the vehicle centre.
    obstacle_intensity: float = 0.3
    obstacle_range_m: float = 1.0
    # Repulsion between vehicles (centre to centre). Must stay below the slot spacing.
    vehicle_intensity: float = 0.3
    vehicle_range_m: float = 1.2
    # Cohesion: attraction to the closest neighbour, only beyond cohesion_min_m, faded in
    # with the vehicle's distance from its own slot (0 at the slot, 1 beyond fade_full_m).
    cohesion_intensity: float = 0.05
    cohesion_min_m: float = 1.6
    cohesion_fade_start_m: float = 0.3
    cohesion_fade_full_m: float = 1.5
    # Attraction to the goal / reference point (the slot at the current time).
    goal_intensity: float = 0.2
    # Blend: the bias is clipped to these fractions of the MPC's input bounds.
    max_bias_fraction_xy: float = 0.5
    max_bias_fraction_z: float = 0.5
    slot_spacing_m: float = 1.6  # formation slot spacing the ranges are checked against

    def __post_init__(self) -> None:
        if not isinstance(self.form, ApfForm):
            raise LocalPlanningParamError(f"ApfParams.form must be an ApfForm, got {self.form!r}")
        _check_positive(self, (
            "obstacle_intensity", "vehicle_intensity", "cohesion_intensity", "goal_intensity",
            "cohesion_min_m", "cohesion_fade_start_m",
        ), allow_zero=True)
        _check_positive(self, ("obstacle_range_m", "vehicle_range_m", "slot_spacing_m"))
        if not self.cohesion_fade_full_m > self.cohesion_fade_start_m:
            raise LocalPlanningParamError(
                f"ApfParams.cohesion_fade_full_m ({self.cohesion_fade_full_m!r}) must exceed "
                f"cohesion_fade_start_m ({self.cohesion_fade_start_m!r})"
            )
        if not self.vehicle_range_m < self.slot_spacing_m:
            raise LocalPlanningParamError(
                f"ApfParams.vehicle_range_m ({self.vehicle_range_m!r}) must stay below the slot "
                f"spacing ({self.slot_spacing_m!r}) or the field pushes vehicles off their slots"
            )
        for name in ("max_bias_fraction_xy", "max_bias_fraction_z"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 <= value <= 1):
                raise LocalPlanningParamError(f"ApfParams.{name} must be in [0, 1], got {value!r}")


def describe(params: MpcParams | ApfParams) -> dict[str, object]:
    """Field name → value (enums as their value), for logs, benches and docs."""
    out: dict[str, object] = {}
    for f in fields(params):
        value = getattr(params, f.name)
        out[f.name] = value.value if isinstance(value, Enum) else value
    return out
