"""The rads command as users run it (a real subprocess)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, SCENES

BALL = str(SCENES / "lattice_11x15_ball.yaml")


def rads(*args, check=True):
    result = subprocess.run([sys.executable, "-m", "rads.cli", *args], capture_output=True, text=True,
                            cwd=ROOT, timeout=120)
    if check and result.returncode != 0:
        raise AssertionError(f"rads {args} failed ({result.returncode}):\n{result.stderr}")
    return result


@pytest.mark.parametrize("command", [[], ["scene"], ["scene", "check"], ["predict"], ["bench"], ["launch"],
                                     ["record"], ["bag"], ["bag", "info"], ["bag", "plot"], ["bag", "report"], ["emulate"]])
def test_every_subcommand_has_help(command):
    result = rads(*command, "--help")
    assert result.stdout.startswith("usage: rads")


def test_scene_check_summarizes_and_fails_on_bad_scene(tmp_path):
    ok = rads("scene", "check", BALL)
    assert "OK" in ok.stdout and "die-off 5 cells" in ok.stdout
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nlattice: {rows: 2, cols: 2}\ncell: {side_mm: 35, thickness_mm: 6, backlash_mm: 1}\n"
                   "actuators: [{name: a, id: 1, cell: [2, 2]}]\n")
    result = rads("scene", "check", str(bad), check=False)
    assert result.returncode == 2
    assert f"{bad}: actuators[0].cell: [2, 2] is outside the 2x2 lattice" in result.stderr


def test_predict_json_shows_hysteresis():
    up = json.loads(rads("predict", BALL, "--step", "row1_centre=55", "--step", "row1_centre=30", "--json").stdout)
    down = json.loads(rads("predict", BALL, "--step", "row1_centre=5", "--step", "row1_centre=30", "--json").stdout)
    a, b = np.array(up["cell_angles_deg"]), np.array(down["cell_angles_deg"])
    assert a.shape == (11, 15) and a[5, 7] == b[5, 7] == pytest.approx(30.0)
    assert a[5, 6] == pytest.approx(30.0 + up["tolerance_deg"])
    assert b[5, 6] == pytest.approx(30.0 - up["tolerance_deg"])
    assert up["die_off_cells"] == 5 and up["servo_targets_deg"]["row1_centre"] == pytest.approx(30.0)


def test_predict_surface_heights():
    result = json.loads(rads("predict", BALL, "--step", "row1_centre=50", "--fidelity", "net", "--json").stdout)
    heights = np.array(result["heights_mm"])
    assert heights.shape == (11, 15) and result["units"]["heights"] == "mm"
    assert heights.min() == heights[5, 7] < -5.0  # the opened servo cell is the bottom of a dimple
    assert np.all(heights[[0, -1], :] == 0) and np.all(heights[:, [0, -1]] == 0)  # suspended sides
    assert np.allclose(heights, heights[::-1], atol=1e-3)  # the scene is mirror-symmetric about row 5
    table = rads("predict", BALL, "--step", "row1_centre=50", "--fidelity", "net_coarse").stdout
    assert "Predicted heights [mm] (net_coarse surface)" in table


def test_predict_with_lock_and_bad_arguments():
    result = json.loads(rads("predict", BALL, "--lock", "0,0=50", "--json").stdout)
    assert result["cell_angles_deg"][0][0] == pytest.approx(50.0)
    for args, message in [(["--step", "ghost=10"], "unknown servo 'ghost'"),
                          (["--step", "row0_left=nan"], "angle must be finite"),
                          (["--step", "row0_left=90"], "outside the cell limits"),
                          (["--step", "row0_left=60,row1_left=0"], "infeasible actuation"),
                          (["--lock", "0,0"], "expected ROW,COL=DEGREES")]:
        bad = rads("predict", BALL, *args, check=False)
        assert bad.returncode == 2, args
        assert message in bad.stderr, (args, bad.stderr)


def test_bench_prints_table_and_writes_png(tmp_path):
    result = rads("bench", "--kinematic", "--out", str(tmp_path / "run"), "--duration", "1")
    assert "Predicted cell angles" in result.stdout and "die-off distance = 5 cells" in result.stdout
    png = tmp_path / "run" / "cell_angles.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("module", ["rads_model.node", "rads_control.node", "rads.recorder", "rads_driver.node",
                                    "rads.foxglove_node", "rads.foxglove_layout"])
def test_every_node_entry_point_has_help(module):
    result = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "usage: python -m " + module in result.stdout


def test_rads_emulate_serves_a_device_until_interrupted(tmp_path):
    import signal

    from rads_driver.dynamixel_bus import DynamixelBus

    link = tmp_path / "ttyEMU"
    process = subprocess.Popen([sys.executable, "-m", "rads.cli", "emulate", "dynamixel", "--servos", "3",
                                "--link", str(link)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert process.stdout.readline().startswith("emulating DYNAMIXEL X-series ids 1..3")
        assert process.stdout.readline().strip() == f"device: {link}"
        bus = DynamixelBus(str(link))
        bus.open()
        assert [bus.ping(i)[0] for i in (1, 2, 3)] == [1020] * 3  # e-Manual: XM430-W350 is model 1020
        bus.close()
    finally:
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=10) == 0
        process.stdout.close()
    assert not link.exists()


def test_the_command_line_offers_the_surface_levels_the_model_has():
    from rads.cli_common import FIDELITIES
    from rads_model.surface import FIDELITIES as MODEL_FIDELITIES

    assert FIDELITIES == MODEL_FIDELITIES
