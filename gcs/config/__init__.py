"""Scenario format v1: TOML → validated, frozen, NED scenario (see docs/scenarios.md).

``from gcs.config import load_scenario, Scenario, ScenarioError``.
"""

from gcs.config.errors import ScenarioError
from gcs.config.loader import load_scenario
from gcs.config.types import (
    Autopilot,
    ClockSpec,
    FleetSpec,
    FormationSpec,
    LinkScheme,
    MissionSpec,
    Phase,
    PhaseKind,
    PlanningSpec,
    Scenario,
    WaypointSet,
)

__all__ = [
    "Autopilot",
    "ClockSpec",
    "FleetSpec",
    "FormationSpec",
    "LinkScheme",
    "MissionSpec",
    "Phase",
    "PhaseKind",
    "PlanningSpec",
    "Scenario",
    "ScenarioError",
    "WaypointSet",
    "load_scenario",
]
