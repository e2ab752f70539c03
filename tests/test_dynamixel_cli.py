"""rads servo scan / rads servo setup against the emulated bus."""

from __future__ import annotations

import io
import struct
from pathlib import Path

import pytest

from conftest import SCENES
from rads.cli import main
from rads_driver.dynamixel_backend import DynamixelBackend
from rads_driver.dynamixel_bus import BusTimeout, DynamixelBus
from rads_driver.emulators.dynamixel_emulator import DynamixelEmulator, ServoConfig
from rads_model.scene import load_scene

SCENE_TEXT = """
name: three_servos
lattice: {rows: 5, cols: 5}
cell: {side_mm: 35.0, thickness_mm: 6.0, backlash_mm: 3.5, angle_min_deg: 0.0, angle_max_deg: 60.0,
       initial_angle_deg: 30.0}
actuators:
  - {name: left, id: 5, cell: [2, 1]}
  - {name: centre, id: 2, cell: [2, 2], min_deg: 10.0, max_deg: 50.0}
  - {name: right, id: 3, cell: [2, 3]}
servo_bus: {protocol: dynamixel, port: /dev/rads_dxl, baud: 1000000, timeout_s: 0.02, retries: 2}
"""
# Position Limit ticks covering each joint range (0 rad = 2048, 4096 ticks per turn):
# 0..60 deg -> 2048..2730.7 -> 2048..2731; 10..50 deg -> 2161.8..2616.9 -> 2161..2617
LIMITS = {5: (2048, 2731), 2: (2161, 2617), 3: (2048, 2731)}


def table(emulator, servo_id):
    servo = emulator.servos[servo_id]
    return {"baud": servo.baud, "mode": servo.table[11], "drive": servo.table[10],
            "limits": struct.unpack_from("<i", servo.table, 52)[0:1] + struct.unpack_from("<i", servo.table, 48)}


@pytest.fixture
def scene_file(tmp_path) -> Path:
    path = tmp_path / "three.yaml"
    path.write_text(SCENE_TEXT)
    return path


@pytest.fixture
def bench(tmp_path):
    """A new servo (id 1, 57600), one set up for the scene but with full limits, one in the wrong mode."""
    servos = [ServoConfig.factory_fresh(), ServoConfig(2, 1_000_000, 20),
              ServoConfig(3, 1_000_000, 20, operating_mode=4)]
    with DynamixelEmulator(servos=servos, link_path=tmp_path / "ttyDXL") as emulator:
        yield emulator


def test_scan_lists_every_servo_at_every_baud(bench, capsys):
    assert main(["servo", "scan", "--port", bench.path, "--bauds", "57600,1000000", "--ids", "1-5"]) == 0
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines()[1:-1]]
    assert [(r[0], r[1], r[2], r[4], r[5]) for r in rows] == [
        ("1", "57600", "XM430-W350", "45", "3"), ("2", "1000000", "XM430-W350", "45", "3"),
        ("3", "1000000", "XM430-W350", "45", "4")]
    assert "3 servo(s) on" in out


def test_scan_with_broadcast_ping(bench, capsys):
    assert main(["servo", "scan", "--port", bench.path, "--bauds", "1000000"]) == 0
    out = capsys.readouterr().out
    assert [line.split()[0] for line in out.splitlines()[1:-1]] == ["2", "3"]


def test_scan_errors(bench, capsys, tmp_path):
    assert main(["servo", "scan", "--port", bench.path, "--bauds", "9600", "--ids", "1"]) == 1
    assert "no servo answered" in capsys.readouterr().err
    assert main(["servo", "scan", "--port", str(tmp_path / "nothing")]) == 1
    assert "cannot open" in capsys.readouterr().err
    for argv in (["servo", "scan"], ["servo", "scan", "--port", "p", "--ids", "300"],
                 ["servo", "scan", "--port", "p", "--bauds", "500000"],
                 ["servo", "scan", "--port", "p", "--ids", "9-2"]):
        with pytest.raises(SystemExit) as usage:
            main(argv)
        assert usage.value.code == 2
    assert "500000 is not an X-series baud rate" in capsys.readouterr().err


def test_setup_asks_first_and_writes_nothing_on_no(bench, scene_file, capsys, monkeypatch):
    monkeypatch.setattr("sys.stdin", io.StringIO("n\n"))
    argv = ["servo", "setup", "--port", bench.path, "--scene", str(scene_file), "--bauds", "57600", "--ids", "1-5"]
    assert main(argv) == 1
    out = capsys.readouterr().out
    assert "left           id 1 at 57600: " in out and "ID 1 -> 5" in out and "Baud Rate 57600 -> 1000000" in out
    assert "right          id 3 at 1000000: " in out and "Operating Mode 4 -> 3" in out
    assert "aborted: nothing written" in out
    assert table(bench, 1)["baud"] == 57600 and table(bench, 3)["mode"] == 4 and 5 not in bench.servos


def test_setup_turns_a_new_servo_into_a_scene_servo_the_bringup_accepts(bench, scene_file, capsys, monkeypatch):
    scene = load_scene(scene_file)
    before = DynamixelBackend(scene, DynamixelBus(bench.path))
    with pytest.raises(BusTimeout, match="does not answer"):
        before.connect()
    before.close()
    monkeypatch.setattr("sys.stdin", io.StringIO("y\n"))
    argv = ["servo", "setup", "--port", bench.path, "--scene", str(scene_file), "--bauds", "57600", "--ids", "1-5"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "verified 3 servo(s) at 1000000 baud" in out
    assert 1 not in bench.servos
    for servo_id, (low, high) in LIMITS.items():
        assert table(bench, servo_id) == {"baud": 1_000_000, "mode": 3, "drive": 0, "limits": (low, high)}
    backend = DynamixelBackend(scene, DynamixelBus(bench.path))
    backend.connect()  # the bring-up check now passes without accept_mismatch
    try:
        assert not any("WARNING" in note for note in backend.bringup_notes)
        assert backend.read_state()[0].keys() == {"left", "centre", "right"}
    finally:
        backend.close()
    assert main(argv + ["--yes"]) == 0  # a second run finds nothing to write
    out = capsys.readouterr().out
    assert out.count("configured, nothing to write") == 3


def test_setup_reports_servos_it_cannot_find(tmp_path, scene_file, capsys):
    with DynamixelEmulator(servos=[ServoConfig(2, 1_000_000, 20)], link_path=tmp_path / "tty") as emulator:
        argv = ["servo", "setup", "--port", emulator.path, "--scene", str(scene_file), "--bauds", "1000000",
                "--ids", "1-5", "--yes"]
        assert main(argv) == 1
        out = capsys.readouterr().out
        assert "left           not found (id 5)" in out and "right          not found (id 3)" in out
        assert table(emulator, 2)["limits"] == LIMITS[2]  # the one present was still set up


def test_setup_usage_errors(capsys, tmp_path):
    firmware = SCENES / "bench_3x3_firmware.yaml"
    assert main(["servo", "setup", "--port", "p", "--scene", str(firmware)]) == 2
    assert "expanding cells only" in capsys.readouterr().err
    no_bus = tmp_path / "no_bus.yaml"
    no_bus.write_text(SCENE_TEXT.replace("servo_bus: {protocol: dynamixel, port: /dev/rads_dxl, baud: 1000000, "
                                         "timeout_s: 0.02, retries: 2}", ""))
    assert main(["servo", "setup", "--port", "p", "--scene", str(no_bus)]) == 2
    assert "no DYNAMIXEL servo_bus in the scene; give --baud" in capsys.readouterr().err
    with pytest.raises(SystemExit) as usage:
        main(["servo", "setup", "--port", "p"])
    assert usage.value.code == 2


@pytest.mark.parametrize("command", [["servo"], ["servo", "scan"], ["servo", "setup"]])
def test_servo_commands_have_help(command, capsys):
    with pytest.raises(SystemExit) as done:
        main([*command, "--help"])
    assert done.value.code == 0 and capsys.readouterr().out.startswith("usage: rads servo")
