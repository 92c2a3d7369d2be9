"""The GIL is released during runs: threads run simulations in parallel, with the same results."""

import threading
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

import pvfc


def _scenarios():
    base = pvfc.Scenario.load("paper-sim")
    return [
        base.replace(**{"duration": 0.6, "rhc.horizon": 0.02 * (1 + i), "rhc.steps": 10 + 2 * i})
        for i in range(8)
    ]


def _run(s):
    run = pvfc.simulate(s, controller="rhc")
    columns = {k: v for k, v in run.trajectory.items() if k != "update_us"}
    return run.summary["integral_cost"], columns


def _cost(s):
    return _run(s)[0]


def test_python_runs_while_a_simulation_does():
    """With the GIL held by a run, this thread's loop would stop until the run ends."""

    def count(seconds):
        n, end = 0, time.perf_counter() + seconds
        while time.perf_counter() < end:
            n += 1
        return n

    alone = count(0.3)
    s = pvfc.Scenario.load("paper-sim").replace(duration=3.0)
    worker = threading.Thread(target=pvfc.simulate, args=(s,), kwargs={"controller": "rhc"})
    worker.start()
    time.sleep(0.02)
    during = count(0.3)
    still_running = worker.is_alive()
    worker.join()
    assert still_running, "the run ended before the measurement did"
    assert during > 0.3 * alone, f"{during} loop turns during a run against {alone} alone"


def test_four_threads_beat_one_and_agree():
    scenarios = _scenarios()
    _run(scenarios[0])  # warm up (first-call costs out of the timing)
    started = time.perf_counter()
    sequential = [_run(s) for s in scenarios]
    t_sequential = time.perf_counter() - started
    started = time.perf_counter()
    with ThreadPoolExecutor(max_workers=4) as pool:
        parallel = list(pool.map(_run, scenarios))
    t_parallel = time.perf_counter() - started
    for i, ((j_s, c_s), (j_p, c_p)) in enumerate(zip(sequential, parallel)):
        assert j_s == j_p, f"scenario {i}: J_I {j_s} alone, {j_p} in the pool"
        assert c_s.keys() == c_p.keys()
        for k in c_s:
            assert np.array_equal(c_s[k], c_p[k], equal_nan=True), f"scenario {i}: column {k} differs"
    speedup = t_sequential / t_parallel
    print(f"8 runs: sequential {t_sequential:.2f} s, 4 threads {t_parallel:.2f} s, speed-up {speedup:.2f}")
    if speedup <= 1.3:
        # Is it the GIL, or a machine whose other core is taken? Processes share no GIL.
        with ProcessPoolExecutor(max_workers=2) as pool:
            list(pool.map(_cost, scenarios[:2]))  # start the workers
            started = time.perf_counter()
            list(pool.map(_cost, scenarios))
        t_processes = time.perf_counter() - started
        capacity = t_sequential / t_processes
        if capacity <= 1.5:
            pytest.skip(
                f"the machine gives this test no second core (2 processes: speed-up {capacity:.2f}; "
                f"4 threads: {speedup:.2f})"
            )
        raise AssertionError(
            f"4 threads: speed-up {speedup:.2f} (sequential {t_sequential:.2f} s, threads "
            f"{t_parallel:.2f} s) while 2 processes reach {capacity:.2f}"
        )
