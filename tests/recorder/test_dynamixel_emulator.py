"""The servo-bus emulator speaks Protocol 1.0 and 2.0 byte for byte: packets from the e-Manual,
checksum / CRC-16 and byte stuffing against dynamixel-sdk's own implementation, error bits,
and the Protocol 2.0 Bus Watchdog."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import dynamixel_sdk as sdk
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from recorder.dynamixel import DynamixelSink, parse_wheels
from recorder.dynamixel_emulator import BusEmulator, crc16, p1_packet, p2_packet, stuff, unstuff
from recorder.dynamixel_tables import BUS_WATCHDOG_TRIPPED, P1_TABLE, P2_TABLE
from sanav_replay.config import SafetyParams

pytestmark = pytest.mark.realtime  # timing-sensitive: run serially, see Makefile


def _exchange(bus: BusEmulator, packet: bytes, expect: int, timeout_s: float = 1.0) -> bytes:
    """Write raw bytes to the bus as a host would and read ``expect`` bytes back."""
    fd = os.open(bus.port, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(fd, packet)
        out = b""
        end = time.monotonic() + timeout_s
        while len(out) < expect and time.monotonic() < end:
            ready, _, _ = select.select([fd], [], [], 0.05)
            if ready:
                out += os.read(fd, 256)
        return out
    finally:
        os.close(fd)


@pytest.fixture
def p1_bus() -> Iterator[BusEmulator]:
    with BusEmulator(1, {1: 107, 2: 107}) as bus:
        yield bus


@pytest.fixture
def p2_bus() -> Iterator[BusEmulator]:
    with BusEmulator(2, {1: 1020, 2: 1020}) as bus:
        yield bus


def test_protocol1_ping_bytes_match_the_emanual(p1_bus: BusEmulator) -> None:
    # e-Manual Protocol 1.0 PING example: FF FF 01 02 01 FB -> status FF FF 01 02 00 FC
    assert p1_packet(1, 0x01) == bytes.fromhex("ffff010201fb")
    assert _exchange(p1_bus, bytes.fromhex("ffff010201fb"), 6) == bytes.fromhex("ffff010200fc")


def test_protocol2_ping_bytes_match_the_emanual(p2_bus: BusEmulator) -> None:
    # e-Manual Protocol 2.0 PING example for ID 1: FF FF FD 00 01 03 00 01 19 4E
    assert p2_packet(1, b"\x01") == bytes.fromhex("fffffd000103000119 4e".replace(" ", ""))
    reply = _exchange(p2_bus, bytes.fromhex("fffffd00010300011 94e".replace(" ", "")), 14)
    assert reply[:9] == bytes.fromhex("fffffd0001070055 00".replace(" ", ""))
    assert int.from_bytes(reply[9:11], "little") == 1020
    assert crc16(reply[:-2]) == int.from_bytes(reply[-2:], "little")


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=1, max_size=40))
def test_crc16_equals_the_sdk(data: bytes) -> None:
    ph = sdk.PacketHandler(2.0)
    assert crc16(data) == ph.updateCRC(0, list(data), len(data))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x01, 0x55]), min_size=1, max_size=30))
def test_byte_stuffing_equals_the_sdk_and_round_trips(payload: list[int]) -> None:
    ph = sdk.PacketHandler(2.0)
    body = bytes(payload)
    packet = [0xFF, 0xFF, 0xFD, 0x00, 1, *(len(body) + 2).to_bytes(2, "little"), *body, 0, 0]
    stuffed = ph.addStuffing(packet)
    assert bytes(stuffed[7:-2]) == stuff(body)
    assert unstuff(stuff(body)) == body
    marker = stuff(body)
    for i in range(len(marker) - 3):
        if marker[i:i + 3] == b"\xff\xff\xfd":
            assert marker[i + 3] == 0xFD  # a header can never appear inside a packet


def test_protocol1_error_bits(p1_bus: BusEmulator) -> None:
    good = p1_packet(1, 0x02, bytes([P1_TABLE.model_number.address, 2]))
    bad = good[:-1] + bytes([good[-1] ^ 0xFF])
    assert _exchange(p1_bus, bad, 6)[4] == 1 << 4  # checksum error
    read_only = p1_packet(1, 0x03, bytes([P1_TABLE.present_speed.address, 0x10, 0x00]))
    assert _exchange(p1_bus, read_only, 6)[4] == 1 << 3  # range error
    assert _exchange(p1_bus, p1_packet(1, 0x42), 6)[4] == 1 << 6  # instruction error
    reply = _exchange(p1_bus, good, 8)
    assert reply[4] == 0 and int.from_bytes(reply[5:7], "little") == 107
    assert _exchange(p1_bus, p1_packet(7, 0x01), 6, timeout_s=0.2) == b""  # nobody has id 7


def _p2_write(dxl_id: int, address: int, data: bytes) -> bytes:
    return p2_packet(dxl_id, bytes([0x03]) + address.to_bytes(2, "little") + data)


def test_protocol2_error_numbers(p2_bus: BusEmulator) -> None:
    ping = p2_packet(1, b"\x01")
    assert _exchange(p2_bus, ping[:-1] + bytes([ping[-1] ^ 1]), 11)[8] == 0x03  # CRC error
    torque_on = _p2_write(1, P2_TABLE.torque_enable.address, b"\x01")
    assert _exchange(p2_bus, torque_on, 11)[8] == 0
    eeprom = _p2_write(1, 11, b"\x01")  # operating mode with torque on
    assert _exchange(p2_bus, eeprom, 11)[8] == 0x07  # access error
    too_fast = _p2_write(1, P2_TABLE.goal_speed.address, (351).to_bytes(4, "little", signed=True))
    assert _exchange(p2_bus, too_fast, 11)[8] == 0x06  # data limit error (Velocity Limit 350)
    assert p2_bus.snapshot()[1]["goal"] == 0


def test_bus_watchdog_stops_the_motor_and_locks_the_goal(p2_bus: BusEmulator) -> None:
    port = sdk.PortHandler(p2_bus.port)
    assert port.openPort() and port.setBaudRate(57600)
    ph = sdk.PacketHandler(2.0)
    try:
        assert ph.write1ByteTxRx(port, 1, 11, 1) == (0, 0)
        assert ph.write1ByteTxRx(port, 1, 64, 1) == (0, 0)
        assert ph.write4ByteTxRx(port, 1, 104, 200) == (0, 0)
        assert ph.write1ByteTxRx(port, 1, 98, 5) == (0, 0)  # 5 x 20 ms
        time.sleep(0.25)
        silent_from = p2_bus.received[-1].mono_ns  # the last instruction packet on the bus
        fired = [e for e in p2_bus.events if e[1] == "watchdog" and e[2] == 1]
        assert fired and 100e6 <= fired[0][0] - silent_from <= 100e6 + 50e6
        assert p2_bus.snapshot()[1]["present"] == 0
        assert ph.read1ByteTxRx(port, 1, 98)[0] == BUS_WATCHDOG_TRIPPED
        assert ph.write4ByteTxRx(port, 1, 104, 100)[1] == 0x04  # goal read-only: data range error
        assert ph.write1ByteTxRx(port, 1, 98, 0) == (0, 0)  # clears the error
        assert ph.write4ByteTxRx(port, 1, 104, 100) == (0, 0)
        assert p2_bus.snapshot()[1]["present"] == 100
    finally:
        port.closePort()


def test_sync_write_reaches_both_servos_without_a_status(p1_bus: BusEmulator) -> None:
    port = sdk.PortHandler(p1_bus.port)
    assert port.openPort()
    ph = sdk.PacketHandler(1.0)
    try:
        for i in (1, 2):
            ph.write2ByteTxRx(port, i, 8, 0)
            ph.write1ByteTxRx(port, i, 24, 1)
        group = sdk.GroupSyncWrite(port, ph, 32, 2)
        group.addParam(1, [0x2C, 0x01])
        group.addParam(2, [0x2C, 0x05])
        assert group.txPacket() == 0
        time.sleep(0.05)
        snap = p1_bus.snapshot()
        assert (snap[1]["present"], snap[2]["present"]) == (300, 1324)
        assert snap[2]["rpm"] == pytest.approx(-33.3)
        assert p1_bus.received[-1].raw == p1_packet(0xFE, 0x83, bytes([32, 2, 1, 0x2C, 0x01, 2, 0x2C, 0x05]))
    finally:
        port.closePort()


def _json_lines(path: Path) -> list[dict[str, object]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def test_the_emulator_runs_detached_and_prints_every_state_change(tmp_path: Path) -> None:
    """`nohup python -m recorder.dynamixel_emulator ... </dev/null &` keeps serving (stdin closed
    at once), prints one JSON line per state change, and ends on SIGTERM."""
    log = tmp_path / "bus.jsonl"
    root = Path(__file__).resolve().parents[2]
    shell = subprocess.run(
        ["sh", "-c", f"nohup {sys.executable} -m recorder.dynamixel_emulator --protocol 2 </dev/null "
                     f">{log} 2>{tmp_path / 'err.txt'} & echo $!"],
        capture_output=True, text=True, cwd=root, timeout=30, check=True)
    pid = int(shell.stdout.strip())
    try:
        deadline = time.monotonic() + 30
        while not log.exists() or not log.read_text().strip():
            assert time.monotonic() < deadline, "the emulator printed no port"
            time.sleep(0.05)
        port = str(_json_lines(log)[0]["port"])
        time.sleep(0.5)
        os.kill(pid, 0)  # still running with its stdin at EOF
        safety = SafetyParams(bus_watchdog_ms=100)
        motors = DynamixelSink(parse_wheels(f"dynamixel:{port}?protocol=2"), safety=safety)
        motors.open()  # the vendor's dynamixel-sdk as the host: wheel mode, torque on
        motors.send_wheel_rates(1.0, 1.0)
        time.sleep(0.1)
        motors._stop_thread.set()  # the host goes silent (as if killed) while driving
        time.sleep(0.5)
        motors.open()  # a new host clears the tripped watchdog
        motors.close()  # speed 0, watchdog off, torque off
        time.sleep(0.2)
        events = [(e["event"], e["id"]) for e in _json_lines(log)[1:]]
        for dxl_id in (1, 2):
            mine = [what for what, i in events if i == dxl_id]
            assert mine[0] == "torque" and "goal" in mine, mine  # torque on, then a goal speed
            fired, cleared = mine.index("watchdog"), mine.index("watchdog_clear")
            assert mine.index("goal") < fired < cleared and mine[-1] == "torque", mine  # ... torque off at the end
        states = [e for e in _json_lines(log)[1:] if e["event"] == "watchdog"]
        assert all(e["torque"] and e["watchdog_tripped"] and e["present"] == 0 for e in states)
    finally:
        os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + 10
    while _alive(pid):
        assert time.monotonic() < deadline, "SIGTERM did not end the emulator"
        time.sleep(0.05)
    assert (tmp_path / "err.txt").read_text() == ""


def _alive(pid: int) -> bool:
    """The detached emulator (nohup's shell started it, so it is not our child) still runs."""
    try:
        os.kill(pid, 0)
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0] != "Z"
    except (ProcessLookupError, FileNotFoundError):
        return False
