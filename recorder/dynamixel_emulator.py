"""A Dynamixel servo bus on a pseudo-terminal, byte for byte, for tests and benchmarks.

:class:`BusEmulator` opens a pty (``os.openpty``), serves it from a thread and answers as
servos on a USB2Dynamixel / U2D2 adapter would: ``dynamixel_sdk.PortHandler(emulator.port)``
opens the slave side like ``/dev/ttyUSB0``. It implements, independently of the SDK:

- Protocol 1.0 packets ``FF FF ID LEN INST P.. CHK`` (checksum ``~(ID+LEN+INST+sum P) & 0xFF``)
  and their status packets ``FF FF ID LEN ERR P.. CHK`` with the error bits (checksum,
  range, instruction, ...);
- Protocol 2.0 packets ``FF FF FD 00 ID LEN_L LEN_H INST P.. CRC_L CRC_H`` (CRC-16, polynomial
  0x8005, as in the Protocol 2.0 e-Manual), byte stuffing (``FF FF FD`` -> ``FF FF FD FD``)
  and status packets (instruction 0x55, error number, alert bit);
- PING, READ, WRITE and SYNC_WRITE on the registers of :mod:`recorder.dynamixel_tables`
  (read-only and EEPROM-with-torque-on writes are refused with the protocol's error);
- the Protocol 2.0 Bus Watchdog(98): with torque on and the watchdog set to N, no
  instruction packet for N x 20 ms stops the motor, sets the register to -1 and makes Goal
  Velocity read-only (Data Range Error) until the register is written 0.

The motor is ideal: Present Speed follows Goal Speed at once while torque is on. Every
instruction packet received is kept in :attr:`BusEmulator.received` with its arrival time.
``python -m recorder.dynamixel_emulator --protocol 2 --ids 1,2`` serves a bus from its own
process: it prints the port, then one JSON line per state change of a servo (``torque``
on/off, ``goal`` speed, ``watchdog`` fired, ``watchdog_clear``, ``responsive``; each line
carries the servo's whole state). It needs no stdin: run detached (``nohup ... </dev/null &``)
it serves until SIGTERM or SIGINT; lines on stdin (``snapshot``, ``mute ID``, ``unmute ID``)
are answered while stdin is open.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import select
import signal
import sys
import threading
import time
import tty
from dataclasses import dataclass, field

from recorder.dynamixel_tables import (
    BUS_WATCHDOG_TRIPPED,
    BUS_WATCHDOG_UNIT_MS,
    P1_RPM_PER_UNIT,
    P2_RPM_PER_UNIT,
    P2_VELOCITY_MODE,
    TABLES,
    ControlTable,
    Register,
    speed_rpm,
)

INST_PING = 0x01
INST_READ = 0x02
INST_WRITE = 0x03
INST_SYNC_WRITE = 0x83
INST_STATUS = 0x55
BROADCAST_ID = 0xFE

P1_ERR_RANGE = 1 << 3
P1_ERR_CHECKSUM = 1 << 4
P1_ERR_INSTRUCTION = 1 << 6
P2_ERR_INSTRUCTION = 0x02
P2_ERR_CRC = 0x03
P2_ERR_DATA_RANGE = 0x04
P2_ERR_DATA_LENGTH = 0x05
P2_ERR_DATA_LIMIT = 0x06
P2_ERR_ACCESS = 0x07


def _crc16_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc16_table()


def crc16(data: bytes) -> int:
    """Protocol 2.0 CRC-16 (poly 0x8005, init 0, not reflected) over ``data``."""
    crc = 0
    for b in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def p1_checksum(body: bytes) -> int:
    """Protocol 1.0 checksum of ID, LEN, INST/ERR and the parameters."""
    return (~sum(body)) & 0xFF


def p1_packet(dxl_id: int, code: int, params: bytes = b"") -> bytes:
    """A Protocol 1.0 packet (instruction or status: ``code`` is INST or ERR)."""
    body = bytes([dxl_id, len(params) + 2, code]) + params
    return b"\xff\xff" + body + bytes([p1_checksum(body)])


def stuff(payload: bytes) -> bytes:
    """Protocol 2.0 byte stuffing of instruction + parameters: FD after every FF FF FD."""
    out = bytearray()
    for b in payload:
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(payload: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(payload):
        out.append(payload[i])
        if (payload[i] == 0xFD and i + 1 < len(payload) and payload[i + 1] == 0xFD
                and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF):
            i += 1
        i += 1
    return bytes(out)


def p2_packet(dxl_id: int, payload: bytes) -> bytes:
    """A Protocol 2.0 packet around ``payload`` (instruction + parameters), stuffed, with CRC."""
    body = stuff(payload)
    head = b"\xff\xff\xfd\x00" + bytes([dxl_id]) + (len(body) + 2).to_bytes(2, "little")
    crc = crc16(head + body)
    return head + body + crc.to_bytes(2, "little")


@dataclass(frozen=True)
class Received:
    """One instruction packet as it arrived."""

    mono_ns: int
    """time.monotonic_ns() when its last byte was read."""
    protocol: int
    dxl_id: int
    instruction: int
    params: bytes
    raw: bytes


@dataclass
class EmulatedServo:
    """One servo's control table and motor state."""

    dxl_id: int
    table: ControlTable
    model_number: int
    voltage_dv: int = 148
    temperature_c: int = 36
    velocity_limit: int = 350
    responsive: bool = True
    """False: the servo is gone (cable pulled): no status packets, writes ignored."""
    memory: bytearray = field(default_factory=bytearray)
    watchdog_tripped_ns: int | None = None
    last_packet_ns: int = 0

    def __post_init__(self) -> None:
        self.memory = bytearray(self.table.size)
        self._put(self.table.model_number, self.model_number)
        if self.table.ccw_angle_limit is not None:
            self._put(self.table.ccw_angle_limit, 4095)  # joint mode out of the box
        if self.table.operating_mode is not None:
            self._put(self.table.operating_mode, 3)  # position mode out of the box
        if self.table.velocity_limit is not None:
            self._put(self.table.velocity_limit, self.velocity_limit)
        self._put(self.table.present_voltage, self.voltage_dv)
        self._put(self.table.present_temperature, self.temperature_c)

    # --- registers -------------------------------------------------------------------------
    def _put(self, reg: Register, value: int) -> None:
        self.memory[reg.address:reg.address + reg.size] = int(value).to_bytes(reg.size, "little", signed=reg.signed)

    def get(self, reg: Register) -> int:
        return int.from_bytes(self.memory[reg.address:reg.address + reg.size], "little", signed=reg.signed)

    @property
    def torque_on(self) -> bool:
        return self.get(self.table.torque_enable) == 1

    @property
    def wheel_mode(self) -> bool:
        t = self.table
        if t.protocol == 1:
            assert t.cw_angle_limit is not None and t.ccw_angle_limit is not None
            return self.get(t.cw_angle_limit) == 0 and self.get(t.ccw_angle_limit) == 0
        assert t.operating_mode is not None
        return self.get(t.operating_mode) == P2_VELOCITY_MODE

    @property
    def goal_speed(self) -> int:
        return self.get(self.table.goal_speed)

    @property
    def present_speed(self) -> int:
        """What Present Speed reads (the motor follows the goal at once in wheel mode, torque on)."""
        return self.get(self.table.present_speed)

    def present_rpm(self) -> float:
        """Signed shaft speed, rpm, counter-clockwise positive."""
        unit = P1_RPM_PER_UNIT if self.table.protocol == 1 else P2_RPM_PER_UNIT
        return speed_rpm(self.table.protocol, self.present_speed, unit)

    def _update_motor(self) -> None:
        running = self.torque_on and self.wheel_mode and self.watchdog_tripped_ns is None
        self._put(self.table.present_speed, self.goal_speed if running else 0)

    def _register_at(self, address: int) -> Register | None:
        for name in ("model_number", "cw_angle_limit", "ccw_angle_limit", "operating_mode", "velocity_limit",
                     "torque_enable", "bus_watchdog", "goal_speed", "present_speed", "present_voltage",
                     "present_temperature"):
            reg = getattr(self.table, name)
            if reg is not None and reg.address <= address < reg.address + reg.size:
                return reg
        return None

    def write(self, address: int, data: bytes) -> int:
        """Apply a WRITE; returns the status error (0 = ok) in the protocol's encoding."""
        p1 = self.table.protocol == 1
        if address + len(data) > self.table.size or not data:
            return P1_ERR_RANGE if p1 else P2_ERR_DATA_LENGTH
        end = address + len(data)
        regs = []
        a = address
        while a < end:
            reg = self._register_at(a)
            if reg is None:
                a += 1
                continue
            if reg.address < address or reg.address + reg.size > end:
                return P1_ERR_RANGE if p1 else P2_ERR_DATA_LENGTH  # partial register write
            regs.append(reg)
            a = reg.address + reg.size
        t = self.table
        for reg in regs:
            if not reg.writable:
                return P1_ERR_RANGE if p1 else P2_ERR_ACCESS
            if reg.eeprom and self.torque_on:
                return P1_ERR_RANGE if p1 else P2_ERR_ACCESS
            value = int.from_bytes(data[reg.address - address:reg.address - address + reg.size], "little",
                                   signed=reg.signed)
            if reg is t.goal_speed:
                if p1 and not 0 <= value <= 2047:
                    return P1_ERR_RANGE
                if not p1:
                    if self.watchdog_tripped_ns is not None:
                        return P2_ERR_DATA_RANGE
                    if abs(value) > self.get_velocity_limit():
                        return P2_ERR_DATA_LIMIT
            if reg is t.torque_enable and value not in (0, 1):
                return P1_ERR_RANGE if p1 else P2_ERR_DATA_RANGE
            if reg is t.bus_watchdog and not (0 <= value <= 127):
                return P2_ERR_DATA_RANGE
        for reg in regs:
            value = int.from_bytes(data[reg.address - address:reg.address - address + reg.size], "little",
                                   signed=reg.signed)
            self._put(reg, value)
            if reg is t.bus_watchdog and value == 0:
                self.watchdog_tripped_ns = None
        self._update_motor()
        return 0

    def get_velocity_limit(self) -> int:
        return self.get(self.table.velocity_limit) if self.table.velocity_limit is not None else 2047

    def read(self, address: int, length: int) -> tuple[int, bytes]:
        if length <= 0 or address + length > self.table.size:
            return (P1_ERR_RANGE if self.table.protocol == 1 else P2_ERR_DATA_LENGTH), b""
        return 0, bytes(self.memory[address:address + length])

    def tick(self, now_ns: int) -> bool:
        """Advance the Bus Watchdog; True when it fired now."""
        reg = self.table.bus_watchdog
        if reg is None or self.watchdog_tripped_ns is not None or not self.torque_on:
            return False
        period = self.get(reg)
        if not 1 <= period <= 127:
            return False
        if now_ns - self.last_packet_ns > period * BUS_WATCHDOG_UNIT_MS * 1_000_000:
            self.watchdog_tripped_ns = now_ns
            self._put(reg, BUS_WATCHDOG_TRIPPED)
            self._put(self.table.goal_speed, 0)
            self._update_motor()
            return True
        return False


class BusEmulator:
    """Servos of one protocol on one pty, answered from a thread (:meth:`start` / :meth:`close`)."""

    def __init__(self, protocol: int, servos: dict[int, int], *, velocity_limit: int = 350,
                 tick_s: float = 0.002) -> None:
        """``servos`` maps id -> model number."""
        if protocol not in TABLES:
            raise ValueError(f"protocol {protocol} is not 1 or 2")
        self.protocol = protocol
        self.servos = {i: EmulatedServo(i, TABLES[protocol], model, velocity_limit=velocity_limit)
                       for i, model in servos.items()}
        self.received: list[Received] = []
        self.events: list[tuple[int, str, int]] = []
        """(monotonic ns, what, id) per state change: 'torque', 'goal', 'watchdog' (fired),
        'watchdog_clear', 'responsive'."""
        self._seen: dict[int, tuple[bool, int, bool, bool]] = {}
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._tick_s = tick_s
        self._buf = bytearray()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="dynamixel-bus", daemon=True)

    def __enter__(self) -> BusEmulator:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def start(self) -> BusEmulator:
        now = time.monotonic_ns()
        for s in self.servos.values():
            s.last_packet_ns = now
            self._seen[s.dxl_id] = self._state_of(s)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    # --- the serving loop ----------------------------------------------------------------
    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], self._tick_s)
            except (OSError, ValueError):
                return
            if ready:
                try:
                    chunk = os.read(self._master, 4096)
                except OSError:
                    chunk = b""
                if chunk:
                    self._buf.extend(chunk)
                    self._parse(time.monotonic_ns())
            now = time.monotonic_ns()
            with self._lock:
                for s in self.servos.values():
                    s.tick(now)
                self._note_changes(now)

    @staticmethod
    def _state_of(servo: EmulatedServo) -> tuple[bool, int, bool, bool]:
        return servo.torque_on, servo.goal_speed, servo.watchdog_tripped_ns is not None, servo.responsive

    def _note_changes(self, now_ns: int) -> None:
        """Record (and report through :meth:`_on_event`) what changed since the last look (lock held)."""
        for s in self.servos.values():
            new = self._state_of(s)
            old = self._seen.get(s.dxl_id, new)
            if new == old:
                continue
            self._seen[s.dxl_id] = new
            changes = []
            if new[2] != old[2]:
                changes.append("watchdog" if new[2] else "watchdog_clear")
            if new[0] != old[0]:
                changes.append("torque")
            if new[1] != old[1]:
                changes.append("goal")
            if new[3] != old[3]:
                changes.append("responsive")
            for what in changes:
                self.events.append((now_ns, what, s.dxl_id))
                self._on_event(what, s)

    def _on_event(self, what: str, servo: EmulatedServo) -> None:
        """Hook for the command-line emulator (prints JSON lines)."""

    def _send(self, data: bytes) -> None:
        with contextlib.suppress(OSError):
            os.write(self._master, data)

    def _parse(self, now_ns: int) -> None:
        while True:
            packet = self._next_p1() if self.protocol == 1 else self._next_p2()
            if packet is None:
                return
            dxl_id, inst, params, ok, raw = packet
            with self._lock:
                self.received.append(Received(now_ns, self.protocol, dxl_id, inst, params, raw))
                # any instruction packet on the bus counts as communication for the watchdog
                for s in self.servos.values():
                    if s.responsive:
                        s.last_packet_ns = now_ns
                self._dispatch(dxl_id, inst, params, ok)

    def _next_p1(self) -> tuple[int, int, bytes, bool, bytes] | None:
        buf = self._buf
        start = buf.find(b"\xff\xff")
        while start >= 0 and start + 2 < len(buf) and buf[start + 2] == 0xFF:
            start += 1  # FF FF FF ...: the header is the last two
        if start < 0:
            del buf[:max(len(buf) - 1, 0)]
            return None
        del buf[:start]
        if len(buf) < 4:
            return None
        length = buf[3]
        if length < 2:
            del buf[:2]
            return self._next_p1()
        total = 4 + length
        if len(buf) < total:
            return None
        raw = bytes(buf[:total])
        del buf[:total]
        body = raw[2:-1]
        ok = p1_checksum(body) == raw[-1]
        return raw[2], raw[4], raw[5:-1], ok, raw

    def _next_p2(self) -> tuple[int, int, bytes, bool, bytes] | None:
        buf = self._buf
        start = buf.find(b"\xff\xff\xfd\x00")
        if start < 0:
            del buf[:max(len(buf) - 3, 0)]
            return None
        del buf[:start]
        if len(buf) < 7:
            return None
        length = int.from_bytes(buf[5:7], "little")
        if length < 3:
            del buf[:4]
            return self._next_p2()
        total = 7 + length
        if len(buf) < total:
            return None
        raw = bytes(buf[:total])
        del buf[:total]
        ok = crc16(raw[:-2]) == int.from_bytes(raw[-2:], "little")
        payload = unstuff(raw[7:-2])
        return raw[4], payload[0], payload[1:], ok, raw

    # --- instructions ------------------------------------------------------------------------
    def _status(self, servo: EmulatedServo, error: int, params: bytes = b"") -> None:
        if not servo.responsive:
            return
        if self.protocol == 1:
            self._send(p1_packet(servo.dxl_id, error, params))
        else:
            self._send(p2_packet(servo.dxl_id, bytes([INST_STATUS, error]) + params))

    def _dispatch(self, dxl_id: int, inst: int, params: bytes, ok: bool) -> None:
        p1 = self.protocol == 1
        if inst == INST_SYNC_WRITE and dxl_id == BROADCAST_ID:
            if ok:
                self._sync_write(params)
            return
        servo = self.servos.get(dxl_id)
        if servo is None or not servo.responsive:
            return
        if not ok:
            self._status(servo, P1_ERR_CHECKSUM if p1 else P2_ERR_CRC)
            return
        if inst == INST_PING:
            if p1:
                self._status(servo, 0)
            else:
                self._status(servo, 0, servo.model_number.to_bytes(2, "little") + bytes([46]))
        elif inst == INST_READ:
            if p1:
                if len(params) != 2:
                    self._status(servo, P1_ERR_INSTRUCTION)
                    return
                address, length = params[0], params[1]
            else:
                if len(params) != 4:
                    self._status(servo, P2_ERR_DATA_LENGTH)
                    return
                address, length = int.from_bytes(params[:2], "little"), int.from_bytes(params[2:], "little")
            error, data = servo.read(address, length)
            self._status(servo, error, data)
        elif inst == INST_WRITE:
            split = 1 if p1 else 2
            if len(params) <= split:
                self._status(servo, P1_ERR_INSTRUCTION if p1 else P2_ERR_DATA_LENGTH)
                return
            address = int.from_bytes(params[:split], "little")
            self._status(servo, servo.write(address, params[split:]))
        else:
            self._status(servo, P1_ERR_INSTRUCTION if p1 else P2_ERR_INSTRUCTION)

    def _sync_write(self, params: bytes) -> None:
        head = 2 if self.protocol == 1 else 4
        if len(params) < head:
            return
        if self.protocol == 1:
            address, length = params[0], params[1]
        else:
            address, length = int.from_bytes(params[:2], "little"), int.from_bytes(params[2:4], "little")
        block = 1 + length
        body = params[head:]
        for i in range(0, len(body) - block + 1, block):
            servo = self.servos.get(body[i])
            if servo is not None and servo.responsive:
                servo.write(address, body[i + 1:i + block])  # sync write: no status packet

    # --- views for tests -----------------------------------------------------------------
    def snapshot(self) -> dict[int, dict[str, int | bool | float]]:
        """Per id: goal and present speed units, torque, wheel mode, watchdog state."""
        with self._lock:
            return {i: {"goal": s.goal_speed, "present": s.present_speed, "torque": s.torque_on,
                        "wheel_mode": s.wheel_mode, "rpm": s.present_rpm(),
                        "watchdog_tripped": s.watchdog_tripped_ns is not None}
                    for i, s in self.servos.items()}

    def present_rpm(self, dxl_id: int) -> float:
        with self._lock:
            return self.servos[dxl_id].present_rpm()

    def set_responsive(self, dxl_id: int, responsive: bool) -> None:
        with self._lock:
            self.servos[dxl_id].responsive = responsive
            self._note_changes(time.monotonic_ns())


_STDOUT_LOCK = threading.Lock()


def _say(message: dict[str, object]) -> None:
    """One JSON line on stdout, written whole: the bus thread's events and the command thread's
    replies never interleave within a line (``print`` writes the text and its newline apart)."""
    with _STDOUT_LOCK:
        sys.stdout.write(json.dumps(message) + "\n")
        sys.stdout.flush()


class _PrintingBus(BusEmulator):
    def _on_event(self, what: str, servo: EmulatedServo) -> None:
        with contextlib.suppress(OSError, ValueError):  # stdout gone (a closed pipe): keep serving
            _say({"event": what, "id": servo.dxl_id, "mono_ns": time.monotonic_ns(),
                  "torque": servo.torque_on, "goal": servo.goal_speed, "present": servo.present_speed,
                  "watchdog_tripped": servo.watchdog_tripped_ns is not None, "responsive": servo.responsive})


class EmulatorProcess:
    """A :class:`BusEmulator` in its own process (``python -m recorder.dynamixel_emulator``), as
    real servos are: nothing the host process does (the GIL, SIGKILL) stops it answering."""

    def __init__(self, protocol: int, ids: tuple[int, ...] = (1, 2), *, model: int | None = None) -> None:
        import queue
        import subprocess

        cmd = [sys.executable, "-m", "recorder.dynamixel_emulator", "--protocol", str(protocol),
               "--ids", ",".join(map(str, ids))]
        if model is not None:
            cmd += ["--model", str(model)]
        self.protocol = protocol
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
        self._replies: queue.Queue[dict[str, object]] = queue.Queue()
        self.events: list[dict[str, object]] = []
        """State changes as reported: {"event": "watchdog" | "watchdog_clear" | "torque" | "goal" |
        "responsive", "id", "mono_ns", "torque", "goal", "present", "watchdog_tripped", "responsive"}."""
        first = self._proc.stdout.readline() if self._proc.stdout else ""
        if not first:
            raise RuntimeError("the bus emulator did not start")
        self.port = str(json.loads(first)["port"])
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self._proc.stdout is not None
        for line in self._proc.stdout:
            msg = json.loads(line)
            if "event" in msg:
                self.events.append(msg)
            else:
                self._replies.put(msg)

    def _ask(self, command: str) -> dict[str, object]:
        assert self._proc.stdin is not None
        self._proc.stdin.write(command + "\n")
        self._proc.stdin.flush()
        return self._replies.get(timeout=10.0)

    def snapshot(self) -> dict[int, dict[str, object]]:
        snap = self._ask("snapshot")["snapshot"]
        assert isinstance(snap, dict)
        return {int(k): v for k, v in snap.items()}

    def set_responsive(self, dxl_id: int, responsive: bool) -> None:
        self._ask(f"{'unmute' if responsive else 'mute'} {dxl_id}")

    def __enter__(self) -> EmulatorProcess:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._proc.poll() is None:
            assert self._proc.stdin is not None
            with contextlib.suppress(OSError):
                self._proc.stdin.close()
            self._proc.terminate()  # stdin's end no longer ends it (it runs detached as well)
            try:
                self._proc.wait(timeout=5.0)
            except Exception:  # noqa: BLE001 - a hung emulator is killed
                self._proc.kill()
                self._proc.wait()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="serve an emulated Dynamixel bus on a pty: prints the port, then one JSON line per state "
                    "change; runs until SIGTERM/SIGINT (stdin is optional: snapshot, mute ID, unmute ID)")
    parser.add_argument("--protocol", type=int, choices=(1, 2), default=1)
    parser.add_argument("--ids", default="1,2")
    parser.add_argument("--model", type=int, default=None, help="model number (default EX-106+ / XM430-W350)")
    args = parser.parse_args(argv)
    model = args.model if args.model is not None else (107 if args.protocol == 1 else 1020)
    stop = threading.Event()

    def on_signal(_signum: int, _frame: object) -> None:
        stop.set()

    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, on_signal)
    bus = _PrintingBus(args.protocol, {int(i): model for i in args.ids.split(",")})
    bus.start()
    _say({"port": bus.port})
    commands = threading.Thread(target=_serve_commands, args=(bus,), name="emulator-stdin", daemon=True)
    commands.start()
    try:
        while not stop.wait(0.5):
            pass
    finally:
        bus.close()
    return 0


def _serve_commands(bus: BusEmulator) -> None:
    """Answer command lines on stdin while it is open; its end (``</dev/null``, a closed pipe)
    leaves the bus serving."""
    try:
        for line in sys.stdin:
            word, _, arg = line.strip().partition(" ")
            if word == "snapshot":
                _say({"snapshot": bus.snapshot()})
            elif word in ("mute", "unmute"):
                bus.set_responsive(int(arg), word == "unmute")
                _say({"ok": word})
    except (OSError, ValueError):
        return


if __name__ == "__main__":
    raise SystemExit(main())
