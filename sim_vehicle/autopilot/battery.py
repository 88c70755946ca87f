"""A simple battery model for SYS_STATUS / BATTERY_STATUS (documented in docs/sim_vehicle.md).

Energy drawn = the bank's rotor power integral (``energy_j``; motor and ESC losses are not
modelled). Capacity E = capacity_mAh * 3.6 * nominal voltage [J]; remaining = 1 - drawn / E.
Cell voltage falls linearly from 4.2 V (full) to 3.5 V (empty); the cell count is the nominal
voltage / 3.7 V, rounded. Current = rotor power / pack voltage.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim_vehicle.params import BatteryParams

CELL_FULL_V = 4.2
CELL_EMPTY_V = 3.5
CELL_NOMINAL_V = 3.7


@dataclass(frozen=True)
class BatteryState:
    remaining_frac: float  # 0..1
    voltage_v: float
    current_a: float
    consumed_mah: float
    consumed_j: float


class BatteryModel:
    """Maps drawn energy and present power to what a battery monitor would report."""

    def __init__(self, battery: BatteryParams) -> None:
        self.capacity_j = battery.capacity_mah * 3.6 * battery.voltage_v
        self.nominal_v = battery.voltage_v
        self.cells = max(1, round(battery.voltage_v / CELL_NOMINAL_V))

    def state(self, energy_j: float, power_w: float) -> BatteryState:
        remaining = min(1.0, max(0.0, 1.0 - energy_j / self.capacity_j))
        voltage = self.cells * (CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * remaining)
        return BatteryState(remaining_frac=remaining, voltage_v=voltage,
                            current_a=max(0.0, power_w) / voltage,
                            consumed_mah=energy_j / self.nominal_v / 3.6, consumed_j=energy_j)
