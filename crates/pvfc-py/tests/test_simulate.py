"""`pvfc.simulate` gives the command line's run: the same J_I, every trajectory column, the same
summary and the same files."""

import numpy as np
import pytest

import pvfc
from conftest import read_json, read_trajectory_csv, without_timing


def assert_columns_equal(python, cli):
    assert list(python) == list(cli), "the trajectory columns differ"
    for name in cli:
        if name == "update_us":  # the solver's wall time: the one machine-dependent column
            continue
        a, b = python[name], cli[name]
        assert a.shape == b.shape, f"{name}: {a.shape} rows in Python, {b.shape} in the CLI"
        # Exact: the CSV prints each f64 in its shortest round-trip form.
        assert np.array_equal(a, b, equal_nan=True), (
            f"column {name} differs: max |Δ| = {np.nanmax(np.abs(a - b)):.3e}"
        )


@pytest.mark.parametrize(
    "controller, vision, duration",
    [("passivity", "points", 0.6), ("rhc", "points", 0.3), ("passivity", "pixels", 0.2)],
)
def test_a_run_equals_the_command_lines(cli, tmp_path, controller, vision, duration):
    out = tmp_path / "cli"
    cli("simulate", "--scenario", "paper-sim", "--controller", controller, "--vision", vision,
        "--duration", duration, "--no-plots", "--out", out)
    run = pvfc.simulate("paper-sim", controller=controller, vision=vision, duration=duration)
    summary = read_json(out / "summary.json")
    assert abs(run.summary["integral_cost"] - summary["integral_cost"]) <= 1e-12
    assert run.summary["integral_cost"] > 0
    assert list(run.summary) == list(summary), "summary keys differ"
    assert without_timing(run.summary) == without_timing(summary)
    assert_columns_equal(run.trajectory, read_trajectory_csv(out / "trajectory.csv"))
    assert run.status == "complete" and run.summary["vision"] == vision


def test_run_save_writes_the_command_lines_files(cli, tmp_path):
    cli("simulate", "--scenario", "paper-sim", "--controller", "passivity", "--duration", 0.3,
        "--out", tmp_path / "cli")
    run = pvfc.simulate("paper-sim", controller="passivity", duration=0.3)
    written = run.save(tmp_path / "py")
    names = sorted(p.name for p in written)
    assert names == sorted(p.name for p in (tmp_path / "cli").iterdir())
    assert names[-1] == "trajectory.csv" and "summary.json" in names and "joints.png" in names
    strip = lambda p: [line.rsplit(",", 1)[0] for line in open(p)]
    assert strip(tmp_path / "py" / "trajectory.csv") == strip(tmp_path / "cli" / "trajectory.csv")
    assert without_timing(read_json(tmp_path / "py" / "summary.json")) == without_timing(
        read_json(tmp_path / "cli" / "summary.json"))
    with pytest.raises(pvfc.ScenarioError) as e:
        run.save(tmp_path / "py")
    assert e.value.field == "out" and "previous run" in str(e.value)
    run.save(tmp_path / "py", overwrite=True, plots=False)
    assert not (tmp_path / "py" / "joints.png").exists()


def test_overrides_reach_the_run_as_the_command_lines_flags(cli, tmp_path):
    s = pvfc.Scenario.load("paper-sim")
    s.rhc.horizon = 0.1
    s.rhc.steps = 10
    s.weights.rho = 5.0
    s.duration = 0.2
    cli("simulate", "--horizon", 0.1, "--steps", 10, "--rho", 5, "--duration", 0.2, "--no-plots",
        "--out", tmp_path / "cli")
    run = pvfc.simulate(s)
    assert run.summary["integral_cost"] == read_json(tmp_path / "cli" / "summary.json")["integral_cost"]
    assert s.rhc.horizon == 0.1 and s.rhc.steps == 10 and s.weights.rho == 5.0


def test_the_trajectory_is_numpy_and_pandas_ready():
    run = pvfc.simulate("paper-sim", controller="passivity", duration=0.1)
    t = run.trajectory["t"]
    assert isinstance(t, np.ndarray) and t.dtype == np.float64
    assert len(t) == 101 and t[0] == 0.0 and abs(t[-1] - 0.1) < 1e-12
    assert not t.flags.writeable
    pd = pytest.importorskip("pandas")
    frame = run.to_pandas()
    assert isinstance(frame, pd.DataFrame) and list(frame.columns) == list(run.trajectory)


def test_progress_is_reported_and_ctrl_c_interrupts():
    seen = []
    pvfc.simulate("paper-sim", controller="passivity", duration=0.2, progress=seen.append)
    assert seen and seen == sorted(seen) and seen[-1] == 1.0

    def interrupt(fraction):
        if fraction > 0.1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pvfc.simulate("paper-sim", controller="passivity", duration=0.5, progress=interrupt)


def test_sigint_stops_a_running_simulation():
    """A real SIGINT (what Ctrl-C sends) during a run stops it at the next check, 0.5 % later."""
    import os
    import signal

    seen = []

    def send_sigint_once(fraction):
        seen.append(fraction)
        if fraction >= 0.05 and len(seen) == len([f for f in seen if f < 0.05]) + 1:
            os.kill(os.getpid(), signal.SIGINT)

    # Python's own SIGINT handler, also where the test runner was started with SIGINT ignored
    # (a background job of a non-interactive shell inherits SIG_IGN, and Python then keeps it).
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            pvfc.simulate("paper-sim", controller="passivity", duration=3.0, progress=send_sigint_once)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert 0.05 <= max(seen) < 0.1, f"the run went on to {max(seen):.3f} after the signal at 0.05"
