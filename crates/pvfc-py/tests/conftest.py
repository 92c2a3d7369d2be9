"""Shared fixtures: the release command-line program the Python results are compared with."""

import csv
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="session")
def cli():
    """Runs `pvfc ARGS…` (the release build, or $PVFC_CLI) and returns its stdout."""
    exe = Path(os.environ.get("PVFC_CLI", REPO / "target" / "release" / "pvfc"))
    if not exe.is_file():
        pytest.fail(f"{exe} is missing: build it with `cargo build --release -p pvfc-cli` (or set PVFC_CLI)")

    def run(*args, cwd=None):
        done = subprocess.run(
            [str(exe), *map(str, args)], capture_output=True, text=True, cwd=cwd
        )
        if done.returncode != 0:
            raise AssertionError(f"pvfc {' '.join(map(str, args))} failed ({done.returncode}):\n{done.stderr}")
        return done.stdout

    return run


def read_trajectory_csv(path):
    """trajectory.csv as {column: float array}."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    data = np.array([[float(v) for v in row] for row in body], dtype=float)
    return {name: data[:, i] for i, name in enumerate(header)}


def read_json(path):
    with open(path) as f:
        return json.load(f)


# Keys whose values are wall-clock times: they differ between any two runs.
TIMING_KEYS = {
    "wall_time_s",
    "mean_update_us",
    "p99_update_us",
    "max_update_us",
    "deadline_misses",
    "initial_solve_us",
    "reinitialisation_us",
    "elapsed_us",
    "update_us",
}


def without_timing(value):
    """A JSON value with every wall-clock entry removed (recursively)."""
    if isinstance(value, dict):
        return {k: without_timing(v) for k, v in value.items() if k not in TIMING_KEYS}
    if isinstance(value, list):
        return [without_timing(v) for v in value]
    return value
