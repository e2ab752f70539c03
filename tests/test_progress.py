"""The progress bar of the long commands: drawn on a terminal's stderr, silent when piped or with --json."""

from __future__ import annotations

import contextlib
import io
import re

from conftest import ROOT
from rads.cli import main
from terminal import terminal

MARCH = ROOT / "data" / "optitrack" / "march_2024"  # two captures: a cheap validation


def test_validate_draws_its_bar_on_a_terminal_and_not_with_json(capsys):
    with terminal() as (_stream, shown):
        assert main(["validate", "--captures", str(MARCH)]) == 0
        drawn = shown()
        assert "[validate]" in drawn and "2/2" in drawn and "capture" in drawn
        assert "lock45_column4_20240319" in capsys.readouterr().out  # the table still on stdout
        assert main(["validate", "--captures", str(MARCH), "--json"]) == 0
        assert shown() == ""
        assert capsys.readouterr().out.lstrip().startswith("{")


def test_validate_is_silent_when_stderr_is_no_terminal(capsys):
    log = io.StringIO()  # a pipe or a file: isatty() is False
    with contextlib.redirect_stderr(log):
        assert main(["validate", "--captures", str(MARCH)]) == 0
    assert log.getvalue() == ""
    assert "lock45_column4_20240319" in capsys.readouterr().out


def test_fit_mechanics_counts_its_grid_points_on_a_terminal(tmp_path, capsys):
    out = tmp_path / "fit.yaml"
    with terminal() as (_stream, shown):
        assert main(["fit-mechanics", "--captures", str(ROOT / "data" / "optitrack" / "multiform"),
                     "--fit", "multiform/t4_48_45_40_40_38_22_30_40_45", "--grid", "small", "--out", str(out)]) == 0
        drawn = shown()
    # the small grid: 2 offsets x 2 dead bands x 2 clamps, then up to 30 evaluations refining offset and clamp
    assert "[fit-mechanics]" in drawn and "38/38" in drawn
    assert "fitting on 1 captures of 1 benches" in drawn
    assert out.is_file() and f"wrote {out}" in capsys.readouterr().out


def test_design_counts_its_forward_solves_on_a_terminal(capsys):
    with terminal() as (_stream, shown):
        assert main(["design", "--target", str(ROOT / "data" / "naca_profiles" / "naca0018.dat"),
                     "--scene", str(ROOT / "scenes" / "lattice_8x11_airfoil.yaml")]) == 0
        drawn = shown()
    solves = int(re.search(r"\((\d+) forward solves", capsys.readouterr().out).group(1))
    assert "[design]" in drawn and f"{solves}solve" in drawn.replace(" ", "")  # an open count: no total
