"""The regime sweep: rate limits and shared surface periods, units of work, and the rads sweep command."""

import contextlib
import csv
import dataclasses
import io
import json
import math
import pickle
from pathlib import Path

import numpy as np
import pytest

from rads.cli import main
from rads.progress import progress_bar
from terminal import terminal
from rads.sweep_commands import parse_orders, parse_values
from rads.cli_common import UsageError
from rads_model.regimes import REGIMES
from rads_model.scene import load_scene
from rads_model.sweep_report import frequency_bands, summary
from rads_model.sweep import (SettingResult, SweepError, SweepSettings, SweepUnit, majority, phase_shift, plan, run_sweep,
                              run_unit, start_offsets_m)
from rads_model.wave_surface import (PeriodSettings, WaveSurfaceError, is_rate_limited, servo_waveform,
                                     surface_period, wave_sequence)

BENCH = Path(__file__).resolve().parent.parent / "scenes" / "lattice_11x15_ball.yaml"
QUICK = PeriodSettings(phases=8, substeps=2, spacing_m=0.01)


@pytest.fixture(scope="module")
def scene():
    return load_scene(BENCH)


def test_the_servos_follow_the_sine_up_to_their_rate_limit(scene):
    # a servo at 120 deg/s follows A sin(2 pi f t) while 2 pi f A <= 120 deg/s: f <= 1.273 Hz at 15 deg
    limit = 120.0 / (2 * math.pi * 15.0)
    assert not is_rate_limited(scene, wave_sequence(scene, (0, 1, 2), 15.0, 0.99 * limit))
    assert is_rate_limited(scene, wave_sequence(scene, (0, 1, 2), 15.0, 1.01 * limit))
    f, samples = 3.0, 64
    names, wave = servo_waveform(scene, wave_sequence(scene, (0, 1, 2), 15.0, f), samples)
    step = np.abs(np.diff(np.vstack([wave, wave[:1]]), axis=0))  # periodic: the last sample wraps to the first
    assert step.max() <= math.radians(120.0) / (f * samples) * (1 + 1e-9)
    amplitude = (wave.max(axis=0) - wave.min(axis=0)) / 2
    # a triangle at full speed: it reaches about 120 deg/s / (4 f) = 10 deg, short of the 15 commanded
    assert np.degrees(amplitude) == pytest.approx(120.0 / (4 * f), rel=0.05)


def test_one_period_of_surfaces_serves_every_frequency_the_servos_follow(scene):
    # the same servo motion in phase gives the same surfaces, whatever the frequency (the net's
    # history included: both are solved through the same phases from the same start)
    slow = surface_period(scene, wave_sequence(scene, (0, 1, 2), 15.0, 0.2), QUICK)
    fast = surface_period(scene, wave_sequence(scene, (0, 1, 2), 15.0, 0.9), QUICK, grid=slow.surface.grid)
    assert not slow.rate_limited and not fast.rate_limited
    # equal up to rounding: the net, solved to its force tolerance, carries that to at most about 1e-11 m
    np.testing.assert_allclose(fast.centres_m, slow.centres_m, atol=1e-9)
    limited = surface_period(scene, wave_sequence(scene, (0, 1, 2), 15.0, 3.0), QUICK, grid=slow.surface.grid)
    assert limited.rate_limited
    assert np.abs(limited.centres_m[..., 2]).max() < np.abs(slow.centres_m[..., 2]).max()  # the servos move less


def test_a_net_that_snaps_on_alternate_periods_gives_surfaces_of_a_two_period_cycle(scene):
    sequence = wave_sequence(scene, (0, 1, 2), 20.0, 1.0)
    cycle = surface_period(scene, sequence, QUICK)
    assert cycle.cycle_periods == 2 and cycle.surface.periodic
    assert len(cycle.centres_m) == 2 * QUICK.phases
    # the same wave, not allowed a cycle longer than one period: it is not periodic, and its transient
    # (as solved, period after period) repeats every second period and not every period
    transient = surface_period(scene, sequence, dataclasses.replace(QUICK, max_cycle=1, max_net_periods=4),
                               cover_periods=5)
    assert transient.cycle_periods == 0 and not transient.surface.periodic
    periods = transient.centres_m[..., 2].reshape((-1, QUICK.phases) + transient.centres_m.shape[1:3]) * 1e3
    assert len(periods) == 6
    assert np.abs(periods[3] - periods[1]).max() <= QUICK.closure_mm
    assert np.abs(periods[4] - periods[2]).max() <= QUICK.closure_mm
    assert np.abs(periods[2] - periods[1]).max() > 1.0  # mm: the net snapped
    # the cycle is those two periods (its knot k at phase k / phases; the transient's at (k + 1) / phases)
    np.testing.assert_allclose(np.roll(cycle.centres_m, -1, axis=0),
                               transient.centres_m[QUICK.phases:3 * QUICK.phases], atol=1e-12)


def test_orders_that_are_the_same_wave_shifted_in_time_share_surfaces(scene):
    # with three rows 120 deg apart, 120 fires each row a third of a period after 012 would: same wave
    assert phase_shift(scene, (1, 2, 0), (0, 1, 2)) == pytest.approx(2 / 3)
    assert phase_shift(scene, (2, 0, 1), (0, 1, 2)) == pytest.approx(1 / 3)
    assert phase_shift(scene, (0, 2, 1), (0, 1, 2)) is None  # the other direction
    orders = [(0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)]
    units = plan(scene, orders, [0.5], [15.0])
    assert [u.order for u in units] == [(0, 1, 2), (0, 2, 1)]
    assert [o for o, _, _ in units[0].settings_list] == [(0, 1, 2), (1, 2, 0), (2, 0, 1)]
    # whatever else the grid holds, or in which order: a wave runs on its family's reference surfaces
    assert [u.order for u in plan(scene, [(2, 1, 0), (1, 2, 0)], [0.5], [15.0])] == [(0, 2, 1), (0, 1, 2)]


def test_a_grid_is_cut_into_units_of_at_most_max_tables_periods(scene):
    # at 15 deg the servos follow up to 1.27 Hz: 0.5 and 1.0 share one period, 1.5 .. 3.0 need one each
    frequencies = np.round(np.arange(0.5, 3.01, 0.5), 3)
    units = plan(scene, [(0, 1, 2)], frequencies, [15.0])
    assert units[0].settings_list == tuple(((0, 1, 2), 15.0, f) for f in frequencies)
    small = plan(scene, [(0, 1, 2)], frequencies, [15.0], SweepSettings(max_tables=3))
    assert [[f for _, _, f in u.settings_list] for u in small] == [[0.5, 1.0, 1.5, 2.0], [2.5, 3.0]]
    assert pickle.loads(pickle.dumps(units[0])) == units[0]  # a unit travels to any worker
    no_ball = dataclasses.replace(scene, ball=None)
    with pytest.raises(WaveSurfaceError, match="no ball"):
        plan(no_ball, [(0, 1, 2)], [1.0], [15.0])


def test_a_unit_runs_every_setting_and_classifies_each(scene):
    entries = (((0, 1, 2), 15.0, 0.5), ((0, 1, 2), 15.0, 3.0), ((1, 2, 0), 10.0, 0.5))
    unit = SweepUnit(scene, (0, 1, 2), entries, SweepSettings(duration_s=1.0, period=QUICK))
    results = run_unit(unit)
    assert [(r.order, r.amplitude_deg, r.frequency_hz) for r in results] == list(entries)
    assert [r.rate_limited for r in results] == [False, True, False]
    for r in results:
        assert r.regime in REGIMES and r.nominal_regime in REGIMES and r.half_step_regime in REGIMES
        assert all(math.isfinite(v) for v in r.mean_velocity + r.displacement + r.where)
        # 9 starts and the half step: the majority has at least 2 of the 10 runs, 1 when they all agree
        runs = [r.nominal_regime, r.half_step_regime]
        assert 0.2 <= r.agreement <= 1.0 and (r.agreement == 1.0) <= (len(set(runs)) == 1)
        assert r.robust == (r.agreement >= 0.8)
    back = pickle.loads(pickle.dumps(results))
    assert [(r.frequency_hz, r.regime, r.where) for r in back] == [(r.frequency_hz, r.regime, r.where) for r in results]


def test_a_settings_result_does_not_depend_on_the_unit_it_runs_in(scene):
    # two grids that share a setting but differ in extent and order: each setting's surfaces are
    # built cold, so the shared one gives the same regime and the same displacement
    settings = SweepSettings(duration_s=2.0, period=QUICK, starts_per_side=2)
    shared = ((0, 1, 2), 15.0, 0.5)
    alone = run_unit(SweepUnit(scene, (0, 1, 2), (shared,), settings))[0]
    among = run_unit(SweepUnit(scene, (0, 1, 2), (((2, 0, 1), 20.0, 0.5), ((0, 1, 2), 10.0, 0.5), shared,
                                                  ((0, 1, 2), 15.0, 3.0)), settings))[2]
    assert (among.order, among.amplitude_deg, among.frequency_hz) == shared
    assert (among.regime, among.agreement, among.nominal_regime) == (alone.regime, alone.agreement, alone.nominal_regime)
    assert np.hypot(*np.subtract(among.displacement, alone.displacement)) < 1e-3


def test_the_ensemble_and_the_majority():
    offsets = start_offsets_m(SweepSettings(starts_per_side=3, start_box_m=0.01))
    assert offsets.shape == (9, 2) and tuple(offsets[0]) == (0.0, 0.0)  # the nominal start first
    assert np.abs(offsets).max() == pytest.approx(0.005) and len({tuple(o) for o in offsets}) == 9
    assert majority(["static"] * 7 + ["back_and_forth"] * 3, "back_and_forth") == ("static", 0.7)
    # a tie goes to the nominal run's regime, else to the first in REGIMES
    assert majority(["static", "static", "leaves", "leaves"], "leaves") == ("leaves", 0.5)
    assert majority(["static", "static", "leaves", "leaves", "follows"], "follows")[0] == "static"


def _result(order, amplitude, f, regime, where=(0.0, 0.0), agreement=1.0):
    nan = math.nan
    return SettingResult(order, amplitude, f, regime, (0.0, 0.0), (0.0, 0.0), 0.0, 0.0, where, nan, False, 0, 0, 1,
                         0.0, agreement, regime, regime, 1)


def test_the_summary_names_each_orders_frequency_bands_per_regime():
    grid = [0.1, 0.2, 0.3, 0.4, 0.5]
    assert frequency_bands([0.1, 0.2, 0.4], grid) == "0.1-0.2, 0.4"
    assert frequency_bands([0.5, 0.3], grid) == "0.3, 0.5"  # not neighbours on the grid
    results = [_result((0, 1, 2), 15.0, f, "static" if f < 0.3 else "follows", (0.26 + f / 10, 0.19),
                       agreement=0.7 if f == 0.5 else 0.9) for f in grid]
    results += [_result((0, 2, 1), 15.0, f, "rolls_back") for f in grid]
    table = summary(results).splitlines()
    assert table[0].startswith("9 of 10 settings (90%) are robust")
    assert table[2].startswith("Amplitude 15 deg")
    row_012 = next(line for line in table if line.startswith("| 012 |")).split(" | ")
    assert row_012[1] == "0.3-0.4"  # follows, robustly (0.5 is not robust)
    assert row_012[3] == "0.1-0.2 (at 270..280, 190..190)"  # static, where it rests
    assert row_012[6] == "0.5 |"  # not robust
    row_021 = next(line for line in table if line.startswith("| 021 |")).split(" | ")
    assert row_021[4] == "0.1-0.5" and row_021[1] == "-" and row_021[6] == "- |"


def test_the_progress_bar_shows_on_a_terminal_only(tmp_path):
    with terminal(redirect=False) as (stream, shown), open(tmp_path / "log", "w") as log:
        with progress_bar(3, stream, quiet=False) as bar:
            bar.update(3)
        assert progress_bar(3, stream, quiet=True).disable  # --json
        with progress_bar(3, log, quiet=False) as bar:  # not a terminal
            assert bar.disable
            bar.update(3)
        drawn = shown()
    assert "3/3" in drawn and "[sweep]" in drawn
    assert (tmp_path / "log").read_text() == ""


def test_lists_and_ranges_on_the_command_line():
    assert parse_values("0.1:0.5:0.1", "f") == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5])
    assert parse_values("10,15,20", "a") == [10.0, 15.0, 20.0]
    assert parse_orders("012,210", 3) == [(0, 1, 2), (2, 1, 0)]
    with pytest.raises(UsageError, match="permutation"):
        parse_orders("011", 3)
    with pytest.raises(UsageError, match="start:stop:step"):
        parse_values("1:x:2", "--frequencies")
    with pytest.raises(UsageError, match="step > 0"):
        parse_values("1:2:0", "--frequencies")


#: A small grid for the command: two orders (two units), one setting each, half a second.
SMALL = ["--orders", "012,021", "--frequencies", "0.5", "--amplitudes", "15", "--duration", "0.5", "--phases", "4"]


def _rows(path: Path) -> list[dict]:
    with open(path) as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    """The small grid through ``rads sweep`` on one local worker process: (status, out folder, stdout)."""
    out = tmp_path_factory.mktemp("local") / "sweep"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        status = main(["sweep", str(BENCH), *SMALL, "--workers", "1", "--out", str(out)])
    return status, out, printed.getvalue()


def test_rads_sweep_writes_the_csv_and_the_heat_map(local_sweep, tmp_path, capsys):
    status, out, printed = local_sweep
    assert status == 0
    rows = _rows(out / "regimes.csv")
    assert [(r["order"], r["frequency_hz"], r["amplitude_deg"]) for r in rows] == [("012", "0.5", "15"),
                                                                                   ("021", "0.5", "15")]
    assert all(r["regime"] in REGIMES for r in rows)
    assert (out / "regimes.png").stat().st_size > 1000
    assert "| 021 |" in (out / "summary.md").read_text()
    assert "amplitude 15 deg" in printed
    assert main(["sweep", str(BENCH), "--orders", "013", "--out", str(tmp_path / "x")]) == 2
    assert "not an order" in capsys.readouterr().err


def test_rads_sweep_check_rebuilds_settings_alone_at_half_the_step(tmp_path, capsys):
    out = tmp_path / "checked"
    grid = ["--orders", "120", "--frequencies", "0.5", "--amplitudes", "15", "--duration", "0.5", "--phases", "4",
            "--starts", "2", "--workers", "1"]
    assert main(["sweep", str(BENCH), *grid, "--check", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "check: " in printed and "settings" in printed
    checked = _rows(out / "check.csv")
    mapped = _rows(out / "regimes.csv")
    assert [(r["order"], r["regime"]) for r in checked] == [(r["order"], r["regime"]) for r in mapped]
    assert all(r["reproduced"] == str(int(r["check_regime"] == r["regime"])) for r in checked)
    for bad, words in ((["--check", "0"], "--check"), (["--check", "1.5"], "--check"), (["--starts", "0"], "--starts")):
        assert main(["sweep", str(BENCH), *grid, *bad, "--out", str(tmp_path / "bad")]) == 2
        assert words in capsys.readouterr().err
    with pytest.raises(SystemExit) as stopped:  # refused by the parser
        main(["sweep", str(BENCH), *grid, "--start-box-mm=-1", "--out", str(tmp_path / "bad")])
    assert stopped.value.code == 2 and "--start-box-mm" in capsys.readouterr().err


def test_rads_sweep_on_a_dask_cluster_gives_the_local_results(local_sweep, tmp_path, capsys):
    from distributed import LocalCluster

    _, local_out, _ = local_sweep
    out = tmp_path / "cluster"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        status = main(["sweep", str(BENCH), *SMALL, "--scheduler", cluster.scheduler_address, "--json",
                       "--out", str(out)])
        computed = cluster.scheduler.task_prefixes["run_unit"].all_durations["compute"]
    assert status == 0
    assert computed > 0  # the units ran on the cluster's worker
    report = json.loads(capsys.readouterr().out)  # --json: one object on stdout, nothing else
    assert report["csv"] == str((out / "regimes.csv").resolve())
    local = _rows(local_out / "regimes.csv")
    assert _rows(out / "regimes.csv") == local  # the same runs, wherever they ran
    assert [(r["order"], r["regime"]) for r in report["results"]] == [(r["order"], r["regime"]) for r in local]
    assert [r["where_y_mm"] for r in report["results"]] == pytest.approx([float(r["where_y_mm"]) for r in local],
                                                                         abs=1e-3)


def test_a_scheduler_out_of_reach_is_named(scene):
    units = plan(scene, [(0, 1, 2)], [0.5], [15.0], SweepSettings(duration_s=0.5, period=QUICK))
    with pytest.raises(SweepError, match="no Dask scheduler reachable at 'tcp://127.0.0.1:9'"):
        run_sweep(units, scheduler="tcp://127.0.0.1:9", connect_timeout_s=1.0)
