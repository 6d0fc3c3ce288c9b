"""`sanav wheels check|jog`: bring-up of Dynamixel wheels before the first run.

``check`` pings both servos and prints model, voltage, temperature, present speed and torque
(nothing moves). ``jog --left 50 --right 50 --seconds 1`` drives both wheels at the given
speeds in the protocol's units (positive = the wheel rolls forward, after the configured
signs), then stops them (speed 0, torque off) however the jog ends.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from recorder.dynamixel import ServoStatus, WheelsConfig

HELP = "check (ping, model, voltage, temperature, speed) or jog Dynamixel wheels"

EXAMPLES = """\
sanav wheels check --wheels "dynamixel:/dev/ttyUSB0?ids=1,2&protocol=1"
sanav wheels check --wheels robot.json --json
sanav wheels jog --wheels robot.json --left 50 --right 50 --seconds 1
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", choices=("check", "jog"), help="check: read only; jog: drive briefly")
    parser.add_argument("--wheels", required=True, metavar="SPEC",
                        help="dynamixel:/dev/ttyUSB0?ids=1,2&protocol=1&baud=57600&signs=1,-1 or a robot .json file")
    parser.add_argument("--left", type=float, default=0.0,
                        help="jog: left wheel speed in the protocol's units (0.111 rpm P1, 0.229 rpm P2), + = forward")
    parser.add_argument("--right", type=float, default=0.0, help="jog: right wheel speed, same units")
    parser.add_argument("--seconds", type=float, default=1.0, help="jog: how long to drive (at most 10 s)")
    parser.add_argument("--json", action="store_true", help="check: print the servos' status as JSON")


def check_report(cfg: WheelsConfig, statuses: list[ServoStatus]) -> dict[str, Any]:
    """The ``sanav wheels check --json`` document (schema sanav_replay/schemas/wheels_check.json).

    A servo is ``ok`` when it answered, is a known wheel model for the protocol and every read
    succeeded (a servo that does not answer or reports an error fails the whole check, exit 3).
    Voltage in V, temperature in degrees C, present speed in register units and shaft rpm;
    ``bus_watchdog`` (Protocol 2.0) is ``tripped`` when it fired: the wheel is stopped whatever
    ``torque_on`` says, until :data:`WATCHDOG_CLEARS` happens.
    """
    servos = [{"side": s.side, "id": s.dxl_id, "model_number": s.model_number, "model": s.model,
               "voltage_v": s.voltage_v, "temperature_c": s.temperature_c, "present_speed_units": s.present_units,
               "present_speed_rpm": s.present_rpm, "torque_on": s.torque_on, "bus_watchdog": s.bus_watchdog,
               "bus_watchdog_ms": s.bus_watchdog_ms, "ok": s.model != "unknown"}
              for s in statuses]
    return {"port": cfg.port, "protocol": cfg.protocol, "baud": cfg.baud, "servos": servos,
            "ok": all(s["ok"] for s in servos)}


WATCHDOG_CLEARS = ("writing 0 to its Bus Watchdog register, which `sanav wheels jog` and `sanav record --wheels` "
                   "do when they start (or power-cycle the servo)")
"""What clears a tripped Protocol 2.0 bus watchdog (stated by ``wheels check``)."""


def _torque_text(s: ServoStatus) -> str:
    if s.bus_watchdog == "tripped":
        return "stopped (bus watchdog tripped)"
    return "on" if s.torque_on else "off"


def run(args: argparse.Namespace) -> int:
    import time

    from recorder.dynamixel import DynamixelSink, parse_wheels
    from sanav_replay.errors import UsageError
    from sanav_replay.kinematics import RPM_TO_RAD_S

    cfg = parse_wheels(args.wheels)
    sink = DynamixelSink(cfg)
    if args.action == "check":
        sink.connect()
        try:
            statuses = sink.status()
        finally:
            sink.close()
        if args.json:
            from sanav_replay.json_output import print_json

            print_json(check_report(cfg, statuses))
            return 0
        print(f"{cfg.port}  protocol {cfg.protocol}.0  {cfg.baud} baud")
        print(f"{'side':<6} {'id':>3} {'model':<14} {'volt V':>7} {'temp C':>7} {'speed':>7} {'rpm':>8} torque")
        for s in statuses:
            print(f"{s.side:<6} {s.dxl_id:>3} {s.model_number:>4} {s.model:<9} {s.voltage_v:>7.1f} "
                  f"{s.temperature_c:>7d} {s.present_units:>7d} {s.present_rpm:>8.2f} {_torque_text(s)}")
        for s in statuses:
            if s.bus_watchdog == "tripped":
                print(f"servo id {s.dxl_id}: its bus watchdog fired (the host went silent while driving); the wheel "
                      f"is stopped and takes no speed until cleared by {WATCHDOG_CLEARS}")
        return 0
    if not 0 < args.seconds <= 10:
        raise UsageError(f"--seconds {args.seconds} must be in (0, 10]", hint="jog for a second or two")
    per_unit = cfg.unit_rpm * RPM_TO_RAD_S
    with sink:
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            sink.send_wheel_rates(args.left * per_unit, args.right * per_unit)
            time.sleep(0.05)
        left, right, saturated = sink.wire_units()
        sink.stop()
    print(f"jogged {args.seconds:.1f} s: sent left {left}, right {right}{' (saturated)' if saturated else ''}; "
          f"wheels stopped, torque off")
    return 0
