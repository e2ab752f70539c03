"""The authors' bench through the stack: rads launch --driver on the emulated firmware board."""

from __future__ import annotations

import math

import numpy as np

from conftest import SCENES
from ros_helpers import fresh_domain_id, rads_process, ros_env
from rads_driver.emulators.firmware_emulator import FirmwareEmulator
from test_stack import read_bag

FIRMWARE = str(SCENES / "bench_3x3_firmware.yaml")


def test_a_first_run_on_the_authors_bench_moves_it_and_the_predictor_takes_its_states(tmp_path):
    env = ros_env(tmp_path, fresh_domain_id())
    bag = tmp_path / "bag"
    with FirmwareEmulator(link_path=tmp_path / "ttyACM0") as board:
        run = rads_process(["launch", FIRMWARE, "--driver", "--port", board.path, "--record", str(bag),
                            "--duration", "12"], env)
        assert run.finish(timeout=120) == 0, run.output()
        accepted = board.accepted
    output = run.output()
    assert "all nodes stopped cleanly" in output
    assert accepted, f"the board took no line: {output}"
    linear, expanding = accepted[0][1]
    servos = (0, 1, 2, 4, 6, 7, 8)
    # the scene's sequence: stages at 4 +/- 2 mm, the three rows at 90 +/- 30 deg.  The board's reset puts
    # its servos at 0 deg: once it has reported that, the driver slews from there at the servos' speed
    # (a first line of 0-2 deg: one loop period's slew, rounded to whole degrees), else it sends the wave's
    # angles at once.  (The board then moves its stages one after another: a 12 s run may see one line only.)
    assert all(2 <= v <= 6 for v in linear), linear
    at_wave = all(60 <= expanding[slot] <= 120 for slot in servos)
    slewing = all(0 <= expanding[slot] <= 5 for slot in servos)
    assert at_wave or slewing, expanding
    assert "ignored measured state" not in output  # unknown stage positions (NaN) are not an error
    states = [m for _, m in read_bag(bag)["/rads/servo/state"]]
    assert len(states[-1].name) == 16
    first, last = dict(zip(states[0].name, states[0].position)), dict(zip(states[-1].name, states[-1].position))
    assert math.isnan(first["linear_0_0"])  # after the board's reset nobody knows where the stages stand
    assert np.isfinite([last[n] for n in last if n.startswith("expand")]).all()
