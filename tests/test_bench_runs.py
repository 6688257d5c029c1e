"""``reprolib bench runs``: the scaling benchmark computes the same records in every setting."""
import pytest

from reprolib.experiments import bench
from reprolib.validation import ConfigError


@pytest.mark.slow  # ~30 s on a quiet machine: 4 smoke runs in spawned processes
def test_bench_runs_same_records_serial_and_parallel():
    res = bench.run(runs=2, episodes=1, profile="smoke", overrides={"steps": 10}, dask=False)
    assert set(res["settings"]) == {"local_1", "local_2"}
    assert res["records_identical"] and res["record_files"] >= 2 * 4  # episodes, losses, evaluations, ... per run
    s = res["settings"]["local_2"]
    assert s["seconds"] > 0 and s["efficiency"] == pytest.approx(res["settings"]["local_1"]["seconds"] / s["seconds"] / 2)
    for s in res["settings"].values():  # the runs' own seconds fit inside the wall time of their workers
        assert 0 < s["run_seconds"] and 0 < s["utilisation"] <= 1
        assert s["utilisation"] == pytest.approx(res["runs"] * s["run_seconds"] / (s["workers"] * s["seconds"]))
    text = bench.format(res)
    assert "local_2" in text and "byte-identical across settings: True" in text and "utilisation" in text


@pytest.mark.parametrize("field,value", [("runs", 0), ("episodes", 1.5), ("workers", 0)])
def test_bench_runs_rejects_bad_sizes(field, value):
    with pytest.raises(ConfigError, match=field):
        bench.run(**{field: value}, dask=False)
