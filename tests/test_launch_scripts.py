"""Launch scripts: ``rads launch x.py ARGS`` and ``python x.py ARGS`` run the same script."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from conftest import ROOT
from ros_helpers import fresh_domain_id, rads_process, ros_env
from rads.cli import main
from test_stack import read_bag

EXAMPLE = ROOT / "examples" / "standing_wave.py"


def test_rads_launch_runs_the_example_script_with_its_arguments(tmp_path):
    env = ros_env(tmp_path, fresh_domain_id())
    bag = tmp_path / "bag"
    run = rads_process(["launch", str(EXAMPLE), "--duration", "6", "--frequency", "0.7", "--record", str(bag)], env)
    assert run.finish(timeout=60) == 0, run.output()
    assert "standing, 0.7 Hz" in run.output()
    topics = read_bag(bag)
    assert set(topics) == {"/rads/run_info", "/rads/servo/state", "/rads/servo/command"}, run.output()
    # the sequencer waited for the script's own recorder too: every command it published is in the bag
    published = int(re.search(r"published (\d+) commands", run.output()).group(1))
    assert published > 0 and len(topics["/rads/servo/command"]) == published
    assert topics["/rads/servo/state"]


def test_scripts_run_directly_and_bad_script_paths_are_named(tmp_path, capsys):
    direct = subprocess.run([sys.executable, str(EXAMPLE), "--help"], capture_output=True, text=True, timeout=60)
    assert direct.returncode == 0, direct.stderr
    assert "the launch-script API" in direct.stdout
    assert main(["launch", str(EXAMPLE), "--help"]) == 0
    assert capsys.readouterr().out == direct.stdout
    assert main(["launch", str(tmp_path / "nope.py")]) == 2
    assert "nope.py: no such launch script" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["discovery-server", "--help"])
    assert "ROS_DISCOVERY_SERVER" in capsys.readouterr().out
