"""Dynamixel facts: control-table addresses, model numbers, speed units, error bits.

Every address, size and initial value is taken from the ROBOTIS e-Manual control tables
(EX-106+ for Protocol 1.0 wheel mode, XM430-W350 for the Protocol 2.0 X series); the sink
(:mod:`recorder.dynamixel`) and the bus emulator (:mod:`recorder.dynamixel_emulator`) both
read them from here.

Protocol 1.0 wheel mode: CW and CCW Angle Limit both 0; Moving Speed 0..1023 turns
counter-clockwise, 1024..2047 clockwise (bit 10 = direction), ~0.111 rpm per unit.
Protocol 2.0 velocity mode: Operating Mode 1; Goal Velocity is a signed 32-bit value,
0.229 rpm per unit, positive = counter-clockwise, limited to +-Velocity Limit.
"""

from __future__ import annotations

from dataclasses import dataclass

P1_RPM_PER_UNIT = 0.111
"""Protocol 1.0 wheel-mode Moving Speed resolution (EX-106+, MX, AX)."""
P2_RPM_PER_UNIT = 0.229
"""Protocol 2.0 X-series Goal / Present Velocity resolution."""
DIRECTION_BIT = 1024
"""Protocol 1.0 wheel mode: speed values at or above this turn clockwise."""
P1_SPEED_MAX = 1023
BUS_WATCHDOG_UNIT_MS = 20
"""Protocol 2.0 Bus Watchdog(98): 1..127 in units of 20 ms; 0 off / clears the error; -1 tripped."""
BUS_WATCHDOG_TRIPPED = 0xFF
"""-1 as the register's byte: the watchdog fired, goal values are read-only until it is cleared."""


@dataclass(frozen=True)
class Register:
    address: int
    size: int
    """Bytes (little endian)."""
    writable: bool = True
    eeprom: bool = False
    """EEPROM registers may only be written with torque off."""
    signed: bool = False


@dataclass(frozen=True)
class ControlTable:
    """The registers one protocol family uses (e-Manual addresses)."""

    protocol: int
    model_number: Register
    torque_enable: Register
    present_speed: Register
    present_voltage: Register
    """0.1 V per unit."""
    present_temperature: Register
    """degrees Celsius."""
    goal_speed: Register
    """P1 Moving Speed(32) / P2 Goal Velocity(104)."""
    cw_angle_limit: Register | None = None
    ccw_angle_limit: Register | None = None
    operating_mode: Register | None = None
    velocity_limit: Register | None = None
    bus_watchdog: Register | None = None
    size: int = 256
    """Bytes of the emulated table."""


P1_TABLE = ControlTable(
    protocol=1,
    model_number=Register(0, 2, writable=False, eeprom=True),
    cw_angle_limit=Register(6, 2, eeprom=True),
    ccw_angle_limit=Register(8, 2, eeprom=True),
    torque_enable=Register(24, 1),
    goal_speed=Register(32, 2),
    present_speed=Register(38, 2, writable=False),
    present_voltage=Register(42, 1, writable=False),
    present_temperature=Register(43, 1, writable=False),
    size=74,
)

P2_TABLE = ControlTable(
    protocol=2,
    model_number=Register(0, 2, writable=False, eeprom=True),
    operating_mode=Register(11, 1, eeprom=True),
    velocity_limit=Register(44, 4, eeprom=True),
    torque_enable=Register(64, 1),
    bus_watchdog=Register(98, 1),
    goal_speed=Register(104, 4, signed=True),
    present_speed=Register(128, 4, writable=False, signed=True),
    present_voltage=Register(144, 2, writable=False),
    present_temperature=Register(146, 1, writable=False),
    size=147 + 1,
)

TABLES = {1: P1_TABLE, 2: P2_TABLE}

P2_VELOCITY_MODE = 1
"""Operating Mode(11) value of velocity control."""

MODELS: dict[int, dict[int, str]] = {
    1: {107: "EX-106+", 12: "AX-12A", 18: "AX-18A", 29: "MX-28", 310: "MX-64", 320: "MX-106"},
    2: {1020: "XM430-W350", 1030: "XM430-W210", 1060: "XL430-W250", 1010: "XH430-W350",
        1120: "XM540-W270", 1130: "XM540-W150", 1200: "XL330-M288", 1190: "XL330-M077"},
}
"""Model numbers (register 0) of servos that can drive a wheel, per protocol."""

P1_ERRORS = ("input voltage", "angle limit", "overheating", "range", "checksum", "overload", "instruction")
"""Protocol 1.0 status error bits 0..6."""
P2_ERRORS = {1: "result fail", 2: "instruction error", 3: "CRC error", 4: "data range error",
             5: "data length error", 6: "data limit error", 7: "access error"}
"""Protocol 2.0 status error numbers (bits 0..6; bit 7 = hardware alert)."""
P2_ALERT_BIT = 0x80


def speed_rpm(protocol: int, units: int, rpm_per_unit: float) -> float:
    """A speed register value (P1 magnitude + direction bit, P2 signed) as shaft rpm, CCW positive."""
    if protocol == 1:
        return (-1.0 if units & DIRECTION_BIT else 1.0) * (units % DIRECTION_BIT) * rpm_per_unit
    return units * rpm_per_unit


def describe_error(protocol: int, error: int) -> str:
    """The status packet's error byte in words ('' when 0)."""
    if error == 0:
        return ""
    if protocol == 1:
        return ", ".join(name for bit, name in enumerate(P1_ERRORS) if error & (1 << bit)) or f"error {error:#x}"
    parts = []
    if error & 0x7F:
        parts.append(P2_ERRORS.get(error & 0x7F, f"error {error & 0x7F}"))
    if error & P2_ALERT_BIT:
        parts.append("hardware alert")
    return ", ".join(parts)
