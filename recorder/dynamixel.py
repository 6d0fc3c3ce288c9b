"""Dynamixel wheels through the vendor's ``dynamixel-sdk``: a :class:`~recorder.sources.WheelSink`.

Configured by a spec ``dynamixel:/dev/ttyUSB0?ids=1,2&protocol=1&baud=57600&signs=1,-1`` or a
robot config file (JSON, ``{"wheels": {"port": ..., "protocol": 1, "ids": [1, 2], ...}}``).

:meth:`DynamixelSink.open` pings both servos and checks their model numbers (a missing or
wrong servo is one :class:`~sanav_replay.errors.WheelsError` before anything moves), puts them
in wheel mode (Protocol 1.0: both angle limits 0; Protocol 2.0: Operating Mode 1, velocity),
switches torque on and, on Protocol 2.0, arms the Bus Watchdog. Each command is one SYNC_WRITE
of both wheels' speeds. Wheel rates are rad/s, positive = the wheel rolls the robot forward;
``signs`` maps them to the servo's counter-clockwise-positive shaft (mirrored mounting: one
side is -1).

A watchdog thread stops the wheels when no new command arrived for
``SafetyParams.command_timeout_s``, keeps the bus watchdog fed while the host is alive, and
reads one register of each servo every ``health_period_s``: a servo that stops answering (or
whose bus watchdog fired) makes the next command raise :class:`WheelsError`.
"""

from __future__ import annotations

import contextlib
import json
import math
import termios
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from recorder.dynamixel_tables import (
    BUS_WATCHDOG_TRIPPED,
    BUS_WATCHDOG_UNIT_MS,
    DIRECTION_BIT,
    MODELS,
    P1_RPM_PER_UNIT,
    P1_SPEED_MAX,
    P2_RPM_PER_UNIT,
    P2_VELOCITY_MODE,
    TABLES,
    Register,
    describe_error,
    speed_rpm,
)
from sanav_replay.config import SafetyParams
from sanav_replay.errors import BusWatchdogError, UsageError, WheelsError
from sanav_replay.kinematics import RPM_TO_RAD_S

SPEC_HINT = "write e.g. dynamixel:/dev/ttyUSB0?ids=1,2&protocol=1&baud=57600&signs=1,-1, or a robot .json file"
BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000, 1152000,
              2000000, 2500000, 3000000, 3500000, 4000000)
"""The rates dynamixel-sdk's PortHandler accepts."""
P2_VELOCITY_UNITS_MAX = 1023
"""The largest |Goal Velocity| recorded (X series Velocity Limit range is 0..1023)."""
def _port_handler(port: str, margin_ms: float) -> Any:
    """dynamixel-sdk's PortHandler with ``SafetyParams.reply_margin_ms`` added to its status timeout."""
    import dynamixel_sdk as sdk

    class PortHandler(sdk.PortHandler):  # type: ignore[misc]
        def setPacketTimeout(self, packet_length: int) -> None:  # noqa: N802 - the SDK's name
            super().setPacketTimeout(packet_length)
            self.packet_timeout += margin_ms

    return PortHandler(port)


@dataclass(frozen=True)
class WheelsConfig:
    """Where the wheel servos are and how they are mounted."""

    port: str
    protocol: int = 1
    baud: int = 57600
    left_id: int = 1
    right_id: int = 2
    left_sign: int = 1
    """+1: the left wheel rolls forward when its shaft turns counter-clockwise; -1: clockwise."""
    right_sign: int = -1
    """Mirrored mounting: the right shaft turns clockwise to roll forward."""
    models: tuple[int, ...] = ()
    """Accepted model numbers; empty = any wheel-capable model of the protocol (dynamixel_tables.MODELS)."""
    rpm_per_unit: float = 0.0
    """Speed unit; 0 = the protocol's (0.111 rpm for 1.0 wheel mode, 0.229 rpm for 2.0)."""

    def __post_init__(self) -> None:
        if self.protocol not in (1, 2):
            raise UsageError(f"wheels protocol {self.protocol} is not 1 or 2", hint=SPEC_HINT)
        if self.baud not in BAUD_RATES:
            raise UsageError(f"wheels baud {self.baud} is not supported",
                             hint=f"use one of {', '.join(map(str, BAUD_RATES))}")
        for name in ("left_id", "right_id"):
            if not 0 <= getattr(self, name) <= 252:
                raise UsageError(f"wheels {name} {getattr(self, name)} is outside 0..252", hint=SPEC_HINT)
        if self.left_id == self.right_id:
            raise UsageError(f"both wheels have id {self.left_id}", hint="give two different ids, e.g. ids=1,2")
        if self.left_sign not in (1, -1) or self.right_sign not in (1, -1):
            raise UsageError("wheel signs must be 1 or -1", hint="e.g. signs=1,-1")
        if not self.port:
            raise UsageError("wheels spec has no serial port", hint=SPEC_HINT)

    @property
    def unit_rpm(self) -> float:
        return self.rpm_per_unit or (P1_RPM_PER_UNIT if self.protocol == 1 else P2_RPM_PER_UNIT)

    def to_metadata(self) -> dict[str, str]:
        return {"driver": "dynamixel", "port": self.port, "protocol": str(self.protocol), "baud": str(self.baud),
                "ids": f"{self.left_id},{self.right_id}", "signs": f"{self.left_sign},{self.right_sign}",
                "rpm_per_unit": repr(self.unit_rpm),
                "units_recorded": "as sent: magnitude 0..1023, +1024 when the shaft turns clockwise"}


def _pair(text: str, what: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"wheels {what}={text!r} is not two integers", hint=SPEC_HINT) from None
    return a, b


def _from_mapping(data: dict[str, Any], where: str) -> WheelsConfig:
    known = {"driver", "port", "protocol", "baud", "ids", "signs", "models", "rpm_per_unit"}
    unknown = set(data) - known
    if unknown:
        raise UsageError(f"{where}: unknown wheels setting {sorted(unknown)[0]!r}",
                         hint=f"known: {', '.join(sorted(known))}")
    if data.get("driver", "dynamixel") != "dynamixel":
        raise UsageError(f"{where}: wheels driver {data['driver']!r} is not supported", hint="use dynamixel")

    def ints(value: Any, what: str) -> tuple[int, ...]:
        if isinstance(value, str):
            return _pair(value, what) if what != "models" else tuple(int(v) for v in value.split(","))
        try:
            return tuple(int(v) for v in value)
        except (TypeError, ValueError):
            raise UsageError(f"{where}: wheels {what} {value!r} is not a list of integers", hint=SPEC_HINT) from None

    kwargs: dict[str, Any] = {"port": str(data.get("port", ""))}
    try:
        if "protocol" in data:
            kwargs["protocol"] = int(float(data["protocol"]))
        if "baud" in data:
            kwargs["baud"] = int(data["baud"])
        if "rpm_per_unit" in data:
            kwargs["rpm_per_unit"] = float(data["rpm_per_unit"])
    except (TypeError, ValueError):
        raise UsageError(f"{where}: protocol, baud and rpm_per_unit must be numbers", hint=SPEC_HINT) from None
    if "ids" in data:
        ids = ints(data["ids"], "ids")
        if len(ids) != 2:
            raise UsageError(f"{where}: wheels ids must be two (left, right)", hint=SPEC_HINT)
        kwargs["left_id"], kwargs["right_id"] = ids
    if "signs" in data:
        signs = ints(data["signs"], "signs")
        if len(signs) != 2:
            raise UsageError(f"{where}: wheels signs must be two (left, right)", hint=SPEC_HINT)
        kwargs["left_sign"], kwargs["right_sign"] = signs
    if "models" in data:
        kwargs["models"] = ints(data["models"], "models")
    return WheelsConfig(**kwargs)


def parse_wheels(spec: str) -> WheelsConfig:
    """``dynamixel:PORT?ids=L,R&protocol=1|2&baud=B&signs=L,R&models=M,..`` or a robot .json file."""
    if spec.startswith("dynamixel:"):
        parts = urlsplit(spec[len("dynamixel:"):])
        port = parts.path
        query = {k: v[-1] for k, v in parse_qs(parts.query, keep_blank_values=True).items()}
        return _from_mapping({"port": port, **query}, spec)
    path = Path(spec)
    if path.suffix.lower() == ".json":
        if not path.is_file():
            raise UsageError(f"robot config {spec} does not exist", hint=SPEC_HINT)
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise UsageError(f"robot config {spec} is not readable JSON ({err})", hint=SPEC_HINT) from None
        wheels = data.get("wheels") if isinstance(data, dict) else None
        if not isinstance(wheels, dict):
            raise UsageError(f"robot config {spec} has no \"wheels\" object", hint=SPEC_HINT)
        return _from_mapping(wheels, spec)
    raise UsageError(f"wheels {spec!r} is neither dynamixel:PORT?... nor a .json robot config", hint=SPEC_HINT)


def shaft_units(rate_rad_s: float, sign: int, cfg: WheelsConfig, limit: int) -> tuple[int, int, bool]:
    """(register value as written, recorded sign-magnitude value, saturated) for one wheel.

    Protocol 1.0: the register value is the wheel-mode speed (magnitude, +1024 clockwise);
    Protocol 2.0: a signed Goal Velocity. The recorded value is sign-magnitude in both.
    """
    shaft_rpm = sign * rate_rad_s / RPM_TO_RAD_S
    if not math.isfinite(shaft_rpm):
        shaft_rpm = 0.0
    magnitude = abs(shaft_rpm) / cfg.unit_rpm
    saturated = magnitude > limit
    units = min(int(round(magnitude)), limit)
    clockwise = shaft_rpm < 0 and units > 0
    recorded = units + (DIRECTION_BIT if clockwise else 0)
    if cfg.protocol == 1:
        return recorded, recorded, saturated
    return (-units if clockwise else units), recorded, saturated


@dataclass(frozen=True)
class ServoStatus:
    """What ``sanav wheels check`` reports for one servo."""

    side: str
    dxl_id: int
    model_number: int
    model: str
    voltage_v: float
    temperature_c: int
    present_units: int
    """Present speed register as read (P1 sign-magnitude, P2 signed)."""
    present_rpm: float
    """Shaft speed, counter-clockwise positive."""
    torque_on: bool
    bus_watchdog: str = "none"
    """Protocol 2.0 Bus Watchdog: 'off', 'armed', 'tripped' (it fired: the motor is stopped and
    takes no Goal Velocity until the register is written 0); 'none' on Protocol 1.0."""
    bus_watchdog_ms: int | None = None
    """The armed period (ms), None unless armed."""


@dataclass
class _WireState:
    left: int = 0
    right: int = 0
    recorded: tuple[int, int, bool] = (0, 0, False)
    last_command_mono: float = field(default_factory=time.monotonic)
    last_tx_mono: float = field(default_factory=time.monotonic)
    last_write_ns: int = 0
    watchdog_stops: int = 0
    driving: bool = False
    """The run's last command asked for motion (a host-watchdog stop does not change it)."""
    fault: WheelsError | None = None
    """What the watchdog thread found (raised by the next command)."""


class DynamixelSink:
    """Two Dynamixel wheels on one bus; use as a context manager (open ... close)."""

    def __init__(self, cfg: WheelsConfig, *, safety: SafetyParams | None = None, max_speed_units: int = P1_SPEED_MAX,
                 port_handler: Any = None) -> None:
        import dynamixel_sdk as sdk

        self.cfg = cfg
        self.safety = safety or SafetyParams()
        self._sdk = sdk
        self.table = TABLES[cfg.protocol]
        self._port = port_handler if port_handler is not None else _port_handler(cfg.port, self.safety.reply_margin_ms)
        self._ph = sdk.PacketHandler(float(cfg.protocol))
        self._limit = max_speed_units if cfg.protocol == 1 else P2_VELOCITY_UNITS_MAX
        self._lock = threading.RLock()
        self._state = _WireState()
        self._open = False
        self._torque = False
        self._armed = False
        self._next_health = 0.0
        self._health_turn = 0
        self._bus_watchdog = (max(1, min(127, round(self.safety.bus_watchdog_ms / BUS_WATCHDOG_UNIT_MS)))
                              if cfg.protocol == 2 and self.safety.bus_watchdog_ms > 0 else 0)
        self._stop_thread = threading.Event()
        self._thread: threading.Thread | None = None
        self.models: dict[int, int] = {}

    # --- lifecycle -------------------------------------------------------------------------
    def __enter__(self) -> DynamixelSink:
        self.open()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def connect(self) -> None:
        """Open the port, ping both servos and check their models (nothing moves)."""
        where = f"{self.cfg.port} at {self.cfg.baud} baud, protocol {self.cfg.protocol}.0"
        try:
            opened = self._port.openPort() and self._port.setBaudRate(self.cfg.baud)
        except Exception as err:  # pyserial raises SerialException / OSError
            raise WheelsError(f"cannot open {self.cfg.port} ({err})",
                              hint="check the adapter is plugged in and you may use it (group dialout)") from None
        if not opened:
            raise WheelsError(f"cannot open {where}", hint="check the port name and baud rate")
        self._open = True
        for side, dxl_id in (("left", self.cfg.left_id), ("right", self.cfg.right_id)):
            model, result, error = self._ph.ping(self._port, dxl_id)
            if result != self._sdk.COMM_SUCCESS:
                self._close_port()
                raise WheelsError(f"{side} wheel servo id {dxl_id} does not answer on {where}",
                                  hint="check power, wiring, id and baud rate (sanav wheels check)")
            known = self.cfg.models or tuple(MODELS[self.cfg.protocol])
            if model not in known:
                self._close_port()
                name = MODELS[1].get(model) or MODELS[2].get(model) or "unknown model"
                raise WheelsError(f"{side} wheel servo id {dxl_id} is model {model} ({name}), not a wheel servo "
                                  f"for protocol {self.cfg.protocol}.0",
                                  hint=f"expected one of {', '.join(map(str, known))}; set models=... if it is right")
            self.models[dxl_id] = model

    def open(self) -> None:
        """Connect, then wheel mode, speed 0, torque on, bus watchdog armed, watchdog thread started."""
        self.connect()
        try:
            t = self.table
            for dxl_id in self.ids:
                self._write(dxl_id, t.torque_enable, 0)  # EEPROM writes need torque off
                if self.cfg.protocol == 1:
                    assert t.cw_angle_limit is not None and t.ccw_angle_limit is not None
                    self._write(dxl_id, t.cw_angle_limit, 0)
                    self._write(dxl_id, t.ccw_angle_limit, 0)
                else:
                    assert t.operating_mode is not None and t.bus_watchdog is not None
                    assert t.velocity_limit is not None
                    self._write(dxl_id, t.bus_watchdog, 0)  # clears a tripped watchdog
                    self._write(dxl_id, t.operating_mode, P2_VELOCITY_MODE)
                    self._limit = min(self._limit, self._read(dxl_id, t.velocity_limit))
                self._write(dxl_id, t.goal_speed, 0)
                self._write(dxl_id, t.torque_enable, 1)
            self._torque = True
        except WheelsError:
            self.close()
            raise
        self._state = _WireState()
        self._stop_thread.clear()
        self._thread = threading.Thread(target=self._watchdog, name="wheels-watchdog", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Speed 0, then (if configured) bus watchdog off and torque off; the port is closed."""
        self._stop_thread.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if not self._open:
            return
        try:
            # a dead port cannot be stopped through; the caller's stop() already said so
            with contextlib.suppress(WheelsError):
                self._sync_write(0, 0)
            if self._torque and self.safety.torque_off_at_end:
                for dxl_id in self.ids:
                    if self.cfg.protocol == 2:
                        assert self.table.bus_watchdog is not None
                        self._try_write(dxl_id, self.table.bus_watchdog, 0)
                    self._try_write(dxl_id, self.table.torque_enable, 0)
                self._torque = False
        finally:
            self._close_port()

    def _arm(self) -> None:
        """(Re-)arm the Protocol 2.0 bus watchdog: clear a tripped one, then set the period."""
        reg = self.table.bus_watchdog
        assert reg is not None
        with self._lock:
            for dxl_id in self.ids:
                self._write(dxl_id, reg, 0)
                self._write(dxl_id, reg, self._bus_watchdog)
            self._armed = True

    def _tripped(self) -> list[int]:
        reg = self.table.bus_watchdog
        assert reg is not None
        return [i for i in self.ids if self._read(i, reg) == BUS_WATCHDOG_TRIPPED]

    def _close_port(self) -> None:
        if self._open:
            # closing a vanished adapter must not mask the real error
            with contextlib.suppress(Exception):
                self._port.closePort()
            self._open = False

    @property
    def ids(self) -> tuple[int, int]:
        return (self.cfg.left_id, self.cfg.right_id)

    @property
    def speed_limit_units(self) -> int:
        return self._limit

    # --- register access -------------------------------------------------------------------
    @contextlib.contextmanager
    def _bus(self) -> Iterator[None]:
        """Hold the bus; an unplugged adapter (pyserial's SerialException, OSError) becomes one WheelsError."""
        with self._lock:
            try:
                yield
            except (OSError, ValueError, TypeError, termios.error) as err:  # SerialException is an OSError
                self._port.is_using = False  # the SDK leaves the port "busy" after a failed transfer
                raise WheelsError(f"the serial port {self.cfg.port} failed ({err})",
                                  hint="check the USB adapter; the run was stopped") from None

    def _write(self, dxl_id: int, reg: Register, value: int) -> None:
        data = int(value).to_bytes(reg.size, "little", signed=reg.signed)
        with self._bus():
            if reg.size == 1:
                result, error = self._ph.write1ByteTxRx(self._port, dxl_id, reg.address, data[0])
            elif reg.size == 2:
                result, error = self._ph.write2ByteTxRx(self._port, dxl_id, reg.address, int.from_bytes(data, "little"))
            else:
                result, error = self._ph.write4ByteTxRx(self._port, dxl_id, reg.address, int.from_bytes(data, "little"))
            self._state.last_tx_mono = time.monotonic()
        self._check(dxl_id, f"write of register {reg.address}", result, error)

    def _try_write(self, dxl_id: int, reg: Register, value: int) -> None:
        with contextlib.suppress(WheelsError):
            self._write(dxl_id, reg, value)

    def _read(self, dxl_id: int, reg: Register) -> int:
        with self._bus():
            data, result, error = self._ph.readTxRx(self._port, dxl_id, reg.address, reg.size)
            self._state.last_tx_mono = time.monotonic()
        self._check(dxl_id, f"read of register {reg.address}", result, error)
        return int.from_bytes(bytes(data[:reg.size]), "little", signed=reg.signed)

    def _check(self, dxl_id: int, what: str, result: int, error: int) -> None:
        if result != self._sdk.COMM_SUCCESS:
            raise WheelsError(f"servo id {dxl_id} does not answer ({what}: {self._ph.getTxRxResult(result)})",
                              hint="check power and wiring; the run was stopped")
        if error:
            raise WheelsError(f"servo id {dxl_id} refused the {what} ({describe_error(self.cfg.protocol, error)})",
                              hint="check the servo with sanav wheels check")

    def _sync_write(self, left: int, right: int) -> None:
        reg = self.table.goal_speed
        group = self._sdk.GroupSyncWrite(self._port, self._ph, reg.address, reg.size)
        for dxl_id, value in ((self.cfg.left_id, left), (self.cfg.right_id, right)):
            group.addParam(dxl_id, list(int(value).to_bytes(reg.size, "little", signed=reg.signed)))
        with self._bus():
            result = group.txPacket()
            now = time.monotonic()
            self._state.last_write_ns = time.perf_counter_ns()
            self._state.last_tx_mono = now
            self._state.left, self._state.right = left, right
        if result != self._sdk.COMM_SUCCESS:
            raise WheelsError(f"cannot send to {self.cfg.port} ({self._ph.getTxRxResult(result)})",
                              hint="check the USB adapter; the run was stopped")

    # --- WheelSink ---------------------------------------------------------------------------
    def send_wheel_rates(self, left_rad_s: float, right_rad_s: float) -> None:
        """One SYNC_WRITE of both wheels (rad/s, positive = forward)."""
        fault = self._state.fault
        if fault is not None:
            raise type(fault)(fault.what, hint="the run was stopped; check the servo with sanav wheels check")
        lw, lrec, lsat = shaft_units(left_rad_s, self.cfg.left_sign, self.cfg, self._limit)
        rw, rrec, rsat = shaft_units(right_rad_s, self.cfg.right_sign, self.cfg, self._limit)
        with self._lock:
            st = self._state
            if self._bus_watchdog and (lw or rw) and not (st.left or st.right):
                # standing -> moving: the watchdog is armed only once the robot moves (start-up planning
                # may hold the host for longer than its period), and it may have fired while standing;
                # standing because the host watchdog stopped a driving robot, it fired while driving
                period_s = self._bus_watchdog * BUS_WATCHDOG_UNIT_MS / 1000.0
                tripped = self._tripped() if self._armed else []
                if tripped and st.driving:
                    raise self._fired_while_driving(tripped[0])
                if tripped or not self._armed or time.monotonic() - st.last_tx_mono > period_s / 2:
                    self._arm()
            self._sync_write(lw, rw)
            st.driving = bool(lw or rw)
            self._state.recorded = (lrec, rrec, lsat or rsat)
            self._state.last_command_mono = time.monotonic()
            self._health_if_due()  # after the command is on the wire: its latency does not pay for the read

    def _health_if_due(self) -> None:
        """Read one servo's health register when ``health_period_s`` has passed (alternating sides)."""
        now = time.monotonic()
        if now < self._next_health:
            return
        self._next_health = now + self.safety.health_period_s
        self._health_turn += 1
        self._health(self.ids[self._health_turn % 2])

    def stop(self) -> None:
        with self._lock:
            self._sync_write(0, 0)
            self._state.driving = False
            self._state.recorded = (0, 0, False)
            self._state.last_command_mono = time.monotonic()
            self._health_if_due()

    def wire_units(self) -> tuple[int, int, bool]:
        """The last command as sent (sign-magnitude: 0..1023, +1024 clockwise) and whether it saturated."""
        return self._state.recorded

    @property
    def last_write_ns(self) -> int:
        """time.perf_counter_ns() when the last command's bytes were handed to the serial port."""
        return self._state.last_write_ns

    @property
    def watchdog_stops(self) -> int:
        return self._state.watchdog_stops

    # --- the watchdog thread ------------------------------------------------------------------
    def _watchdog(self) -> None:
        s = self.safety
        keepalive = self._bus_watchdog * BUS_WATCHDOG_UNIT_MS / 1000.0 / 3.0 if self._bus_watchdog else math.inf
        period = min(s.command_timeout_s / 4.0, keepalive, s.health_period_s / 2.0, 0.05)
        while not self._stop_thread.wait(period):
            now = time.monotonic()
            try:
                with self._lock:
                    st = self._state
                    moving = st.left != 0 or st.right != 0
                    if moving and now - st.last_command_mono > s.command_timeout_s:
                        self._sync_write(0, 0)
                        st.recorded = (0, 0, False)
                        st.watchdog_stops += 1
                    elif now - st.last_tx_mono > keepalive:
                        self._sync_write(st.left, st.right)  # feeds the servos' bus watchdog
                    if now - st.last_command_mono > s.health_period_s:
                        self._health_if_due()  # no commands (a stall): the thread reads instead
            except Exception as err:  # noqa: BLE001 - whatever breaks, the next command must say so
                self._state.fault = err if isinstance(err, WheelsError) else WheelsError(str(err))
                with contextlib.suppress(WheelsError):
                    self._sync_write(0, 0)

    def _health(self, dxl_id: int) -> None:
        if self.cfg.protocol == 2:
            assert self.table.bus_watchdog is not None
            if self._read(dxl_id, self.table.bus_watchdog) == BUS_WATCHDOG_TRIPPED:
                with self._lock:
                    if not (self._state.left or self._state.right or self._state.driving):
                        self._arm()  # fired while standing: nothing was unsafe, re-arm
                        return
                raise self._fired_while_driving(dxl_id)
        else:
            self._read(dxl_id, self.table.present_speed)

    def _fired_while_driving(self, dxl_id: int) -> BusWatchdogError:
        return BusWatchdogError(f"the bus watchdog of servo id {dxl_id} fired while driving (the host was "
                                f"silent for more than {self._bus_watchdog * BUS_WATCHDOG_UNIT_MS} ms)")

    def status_speeds(self) -> tuple[float, float]:
        """Present Speed of (left, right) as shaft rpm, counter-clockwise positive."""
        rpm = []
        for dxl_id in self.ids:
            rpm.append(self._rpm(self._read(dxl_id, self.table.present_speed)))
        return rpm[0], rpm[1]

    def _rpm(self, present: int) -> float:
        """A Present Speed register value as shaft rpm (counter-clockwise positive)."""
        return speed_rpm(self.cfg.protocol, present, self.cfg.unit_rpm)

    # --- bring-up ----------------------------------------------------------------------------
    def status(self) -> list[ServoStatus]:
        """Model, voltage, temperature, present speed and torque of both servos (after connect())."""
        t = self.table
        out = []
        for side, dxl_id in (("left", self.cfg.left_id), ("right", self.cfg.right_id)):
            model = self.models.get(dxl_id) or self._read(dxl_id, t.model_number)
            present = self._read(dxl_id, t.present_speed)
            rpm = self._rpm(present)
            watchdog, period_ms = "none", None
            if t.bus_watchdog is not None:
                raw = self._read(dxl_id, t.bus_watchdog)
                watchdog = "tripped" if raw == BUS_WATCHDOG_TRIPPED else "armed" if raw else "off"
                period_ms = raw * BUS_WATCHDOG_UNIT_MS if watchdog == "armed" else None
            out.append(ServoStatus(
                side, dxl_id, model, MODELS[self.cfg.protocol].get(model, "unknown"),
                self._read(dxl_id, t.present_voltage) / 10.0, self._read(dxl_id, t.present_temperature),
                present, rpm, self._read(dxl_id, t.torque_enable) == 1, watchdog, period_ms,
            ))
        return out


def present_rates_rad_s(sink: DynamixelSink) -> tuple[float, float]:
    """Both wheels' Present Speed read back, as wheel rates (rad/s, positive = forward)."""
    rates = []
    for rpm, sign in zip(sink.status_speeds(), (sink.cfg.left_sign, sink.cfg.right_sign), strict=True):
        rates.append(sign * rpm * RPM_TO_RAD_S)
    return rates[0], rates[1]


class ServoFeedback:
    """Hardware in the loop: commands go to the servos, and the simulator's robot moves with the
    speeds the servos report back (Present Speed), not with the commanded ones."""

    def __init__(self, wheels: DynamixelSink, simulator: Any) -> None:
        self.wheels = wheels
        self.simulator = simulator

    def send_wheel_rates(self, left_rad_s: float, right_rad_s: float) -> None:
        self.wheels.send_wheel_rates(left_rad_s, right_rad_s)
        self.simulator.send_wheel_rates(*present_rates_rad_s(self.wheels))

    def stop(self) -> None:
        self.simulator.stop()
        self.wheels.stop()

    def wire_units(self) -> tuple[int, int, bool]:
        return self.wheels.wire_units()

    @property
    def watchdog_stops(self) -> int:
        return self.wheels.watchdog_stops
