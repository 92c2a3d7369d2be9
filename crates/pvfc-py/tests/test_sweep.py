"""Studies from Python: ``pvfc.sweep`` on its own pool, on a process pool and on a Dask
LocalCluster gives the same results.csv, byte for byte, as ``pvfc sweep`` unsharded and as four
shards merged."""

from concurrent.futures import ProcessPoolExecutor

import pytest

import pvfc

# paper-sim, both controllers, camera-calibration and focal-length errors at two levels, a noise
# seed per sample; 0.3 s runs: 16 runs.
STUDY = """
name = "py-small"
scenario = "paper-sim"
controllers = ["passivity", "rhc"]
seed = 5
samples = 4
levels = [0.0, 1.0]

[set]
duration = 0.3
"noise.pixel_sigma" = 0.5

[[random]]
field = "plant.camera_position_error"
distribution = "normal"
sigma = 0.005
size = 3

[[random]]
field = "plant.focal_length_scale"
distribution = "uniform"
mean = 1.0
half_width = 0.02

[[random]]
field = "seed"
distribution = "seed"
"""


@pytest.fixture(scope="module")
def reference(tmp_path_factory, cli):
    """The study run by the CLI unsharded, and as four shards merged."""
    root = tmp_path_factory.mktemp("sweep")
    study = root / "study.toml"
    study.write_text(STUDY, encoding="utf-8")
    cli("sweep", study, "--out", root / "whole")
    for i in range(4):
        cli("sweep", study, "--shard", f"{i}/4", "--threads", "1", "--out", root / f"shard{i}")
    cli("sweep", "merge", *[root / f"shard{i}" for i in range(4)], "--out", root / "merged")
    whole = (root / "whole" / "results.csv").read_bytes()
    assert (root / "merged" / "results.csv").read_bytes() == whole
    assert (root / "merged" / "summary.md").read_bytes() == (root / "whole" / "summary.md").read_bytes()
    return root, whole


def test_the_library_pool_gives_the_cli_results(reference, tmp_path):
    root, whole = reference
    result = pvfc.sweep(str(root / "study.toml"), out=tmp_path / "local", threads=2)
    assert result.runs == 16
    assert result.results_csv.read_bytes() == whole
    rows = result.rows()
    assert [int(r["run"]) for r in rows] == list(range(16))
    assert {r["controller"] for r in rows} == {"passivity", "rhc"}
    assert all(r["status"] == "complete" for r in rows)
    assert "py-small" in result.summary
    # The TOML text works as well as the file.
    again = pvfc.sweep(STUDY, out=tmp_path / "text")
    assert again.results_csv.read_bytes() == whole


def test_a_process_pool_gives_the_cli_results(reference, tmp_path):
    root, whole = reference
    with ProcessPoolExecutor(2) as pool:
        result = pvfc.sweep(str(root / "study.toml"), executor=pool, out=tmp_path / "pool", batch_size=3)
    assert result.results_csv.read_bytes() == whole


def test_a_dask_local_cluster_gives_the_cli_results(reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    root, whole = reference
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:
        result = pvfc.sweep(str(root / "study.toml"), executor=client.get_executor(), out=tmp_path / "dask")
    assert result.results_csv.read_bytes() == whole
    df = result.to_pandas() if _has_pandas() else None
    if df is not None:
        assert len(df) == 16 and set(df["controller"]) == {"passivity", "rhc"}


def _has_pandas():
    try:
        import pandas  # noqa: F401
    except ImportError:
        return False
    return True


def test_bad_studies_raise_scenario_errors_naming_the_field(tmp_path):
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.sweep(STUDY.replace("sigma = 0.005", "sigma = -1.0"), out=tmp_path / "bad")
    assert e.value.field == "random[0].sigma"
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.sweep(STUDY.replace('"passivity", "rhc"', '"passivity", "pid"'), out=tmp_path / "bad")
    assert e.value.field == "controllers[1]"
