"""Bring-up of a DYNAMIXEL bus: misconfigured servos refused (or accepted on request), clear port errors."""

from __future__ import annotations

import dataclasses
import grp
import os
import subprocess
import sys

import pytest

from conftest import SCENES
from rads_driver.backends import make_backend
from rads_driver.driver import DriverConfig, ServoDriver
from rads_driver.dynamixel_backend import DynamixelBackend
from rads_driver.dynamixel_bus import BusMisconfigured, BusTimeout, DynamixelBus, PortBusy
from rads_driver.emulators.dynamixel_emulator import DynamixelEmulator, ServoConfig
from rads_model.scene import load_scene

BALL = load_scene(SCENES / "lattice_11x15_ball.yaml")
SCENE = dataclasses.replace(BALL, actuators=BALL.actuators[:3], sequence=None)  # ids 1, 2, 3; 0..60 deg
# 0..60 deg with tick 2048 at 0 rad and 4096 ticks per turn: 2048..2730.67, so the limits must cover 2048..2731
SCENE_LOW, SCENE_HIGH = 2048, 2731


def good(servo_id: int, **changes) -> ServoConfig:
    """A servo set up for the scene's bus (1 Mbaud, 20 us return delay) with ``changes``."""
    return ServoConfig(**{"servo_id": servo_id, "baud": 1_000_000, "return_delay_us": 20, **changes})


def backend_for(emulator, accept_mismatch=False) -> DynamixelBackend:
    return DynamixelBackend(SCENE, DynamixelBus(emulator.path, timeout_s=0.02, retries=1), accept_mismatch)


def test_bringup_notes_describe_each_servo(tmp_path):
    with DynamixelEmulator(servos=[good(1), good(2), good(3, return_delay_us=500)], link_path=tmp_path / "tty") as emu:
        backend = backend_for(emu)
        backend.connect()
        backend.close()
    notes = backend.bringup_notes
    assert len(notes) == 3
    assert notes[0].startswith("row0_left (id 1): XM430-W350 (model 1020), firmware 45, position control")
    assert "position limits 0..4095 ticks (-180.0..179.9 deg)" in notes[0] and "return delay 20 us" in notes[0]
    assert "return delay 500 us" in notes[2]
    assert backend.torque_control is True


def test_misconfigured_servos_are_refused_naming_each_setting(tmp_path):
    servos = [good(1, operating_mode=4), good(2, drive_mode=1), good(3, min_position=2100, max_position=2600)]
    with DynamixelEmulator(servos=servos, link_path=tmp_path / "tty") as emu:
        backend = backend_for(emu)
        with pytest.raises(BusMisconfigured) as refused:
            backend.connect()
        backend.close()
        message = str(refused.value)
        assert "row0_left (id 1): Operating Mode (address 11) is 4 (extended position control), expected 3" in message
        assert "row0_centre (id 2): Drive Mode (address 10) is 1" in message
        assert (f"row0_right (id 3): Position Limits (addresses 52/48) are 2100..2600 ticks (4.6..48.5 deg), "
                f"narrower than the scene's joint range {SCENE_LOW}..{SCENE_HIGH} ticks") in message
        assert f"rads servo setup --port {emu.path}" in message
        accepting = backend_for(emu, accept_mismatch=True)
        accepting.connect()
        try:
            warnings = [n for n in accepting.bringup_notes if n.startswith("WARNING accepted mismatch")]
            assert len(warnings) == 3 and "Operating Mode" in warnings[0]
            assert accepting.read_state()[0] == {a.name: 0.0 for a in SCENE.actuators}
        finally:
            accepting.close()


def test_limits_exactly_the_scene_range_and_other_models(tmp_path):
    servos = [good(1, min_position=SCENE_LOW, max_position=SCENE_HIGH), good(2, model=1030),
              good(3, model=30)]  # 1030 is the XM430-W210; 30 is not an X-series model
    with DynamixelEmulator(servos=servos, link_path=tmp_path / "tty") as emu:
        backend = backend_for(emu)
        with pytest.raises(BusMisconfigured) as refused:
            backend.connect()
        backend.close()
    message = str(refused.value)
    assert "1 servo setting(s)" in message and "row0_right (id 3): Model Number (address 0) is 30" in message
    assert "row0_left" not in message and "row0_centre" not in message


def test_missing_servos_are_a_retried_error_that_names_them(tmp_path):
    with DynamixelEmulator(servos=[good(1), good(3)], link_path=tmp_path / "tty") as emu:
        backend = backend_for(emu)
        with pytest.raises(BusTimeout) as missing:
            backend.connect()
        backend.close()
    assert not isinstance(missing.value, BusMisconfigured)
    assert "servo row0_centre (id 2) does not answer" in str(missing.value) and "2 of 3 do" in str(missing.value)


def test_no_servo_answering_points_to_the_factory_settings_and_scan(tmp_path):
    with DynamixelEmulator(servos=[ServoConfig.factory_fresh()], link_path=tmp_path / "tty") as emu:
        backend = backend_for(emu)  # the scene's bus: 1 Mbaud, ids 1..3; the new servo listens at 57600
        with pytest.raises(BusTimeout) as none:
            backend.connect()
        backend.close()
        message = str(none.value)
        assert f"no servo answers on {emu.path} at 1000000 baud" in message
        assert "57600 baud with id 1" in message and f"rads servo scan --port {emu.path}" in message


def test_the_driver_stops_connecting_to_a_misconfigured_bus(tmp_path):
    with DynamixelEmulator(servos=[good(1, operating_mode=1), good(2), good(3)], link_path=tmp_path / "tty") as emu:
        backend = make_backend(SCENE, "dynamixel", emu.path, 1_000_000, 0.02, 1)
        driver = ServoDriver(SCENE, backend, DriverConfig(reconnect_min_s=0.001, reconnect_max_s=0.001))
        for _ in range(5):
            driver.step()
        assert "row0_left (id 1): Operating Mode (address 11) is 1 (velocity control)" in driver.fatal_error
        pings = sum(1 for _, p in emu.packet_log if p.instruction == 0x01)
        assert pings == 3  # one bring-up, no retries
        accepting = make_backend(SCENE, "dynamixel", emu.path, 1_000_000, 0.02, 1, accept_mismatch=True)
        accepting.connect()
        accepting.close()
        assert any("WARNING" in n for n in accepting.bringup_notes)


def test_a_baud_no_x_series_servo_speaks_is_a_misconfiguration(tmp_path):
    with DynamixelEmulator(ids=[1, 2, 3], link_path=tmp_path / "tty") as emu:
        backend = DynamixelBackend(SCENE, DynamixelBus(emu.path, baud=500_000))
        with pytest.raises(BusMisconfigured, match="baud 500000 is not an X-series rate"):
            backend.connect()


def test_a_port_held_by_another_process_is_named(tmp_path):
    with DynamixelEmulator(ids=[1], link_path=tmp_path / "tty") as emu:
        first = DynamixelBus(emu.path)
        first.open()
        try:
            with pytest.raises(PortBusy, match=f"{emu.path}: in use by another process"):
                DynamixelBus(emu.path).open()
        finally:
            first.close()


CHILD = """
import sys
from rads_driver.dynamixel_bus import BusMisconfigured, DynamixelBus, PortPermissionError
try:
    DynamixelBus(sys.argv[1]).open()
except PortPermissionError as error:
    print(f"{type(error).__name__} {isinstance(error, BusMisconfigured)}: {error}")
    sys.exit(0)
print("opened")
sys.exit(3)
"""


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to open the port as another user")
def test_permission_denied_names_the_port_group_and_fix():
    master, slave = os.openpty()
    path = os.ttyname(slave)
    os.close(slave)
    try:
        dialout = grp.getgrnam("dialout").gr_gid
        os.chown(path, 0, dialout)
        os.chmod(path, 0o660)
        nobody = 65534
        result = subprocess.run([sys.executable, "-c", CHILD, path], user=nobody, group=nobody, extra_groups=[],
                                capture_output=True, text=True, timeout=120, cwd="/")
    finally:
        os.close(master)
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    assert out.startswith("PortPermissionError True: ")
    assert f"{path}: permission denied for user nobody" in out
    assert "crw-rw----" in out and "group dialout" in out
    assert "sudo usermod -aG dialout $USER, then log out and in again" in out
