"""Overhead: a 3 s paper-sim passivity run through Python takes at most 1.2× the command line's
simulation time (the `wall_time_s` of its summary.json)."""

import time

import pvfc
from conftest import read_json


def test_a_3s_passivity_run_costs_what_the_cli_costs(cli, tmp_path):
    cli_times, py_times = [], []
    for i in range(3):
        cli("simulate", "--controller", "passivity", "--no-plots", "--out", tmp_path / f"cli{i}")
        cli_times.append(read_json(tmp_path / f"cli{i}" / "summary.json")["wall_time_s"])
        started = time.perf_counter()
        run = pvfc.simulate("paper-sim", controller="passivity")
        trajectory = run.trajectory  # the numpy columns included
        py_times.append(time.perf_counter() - started)
        assert len(trajectory["t"]) == 3001
    ratio = min(py_times) / min(cli_times)
    print(f"3 s paper-sim passivity: CLI simulation {min(cli_times):.3f} s, Python call {min(py_times):.3f} s, ratio {ratio:.3f}")
    assert ratio <= 1.2, f"Python {min(py_times):.3f} s vs CLI {min(cli_times):.3f} s"
