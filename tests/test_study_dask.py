"""Studies on Dask: a 2-worker LocalCluster gives the serial run's results exactly, a worker
killed mid-study loses no finished case and the study completes, and every cluster started
here is closed."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import pytest

pytest.importorskip("pyarrow")
distributed = pytest.importorskip("distributed")

from adaptive_tracking.study import expand, parse_spec, read_results, run_study
from adaptive_tracking.study.dask_executor import dask_client
from adaptive_tracking.study.worker_setup import sigint_ignored

SPEC = """
[study]
name = "dask"
seed = 11
duration = 0.4
samples = 3
[[study.robots]]
robot = "space_robot_2link"
[study.controllers]
names = ["abttc", "ajac"]
[study.factors]
payload = { uniform = [0.0, 1.0] }
param_error = { choice = [0.1, 0.3] }
"""
TIMING = {"wall_time_s", "case_wall_time_s", "worker"}


def without_timing(rows):
    return [{k: v for k, v in row.items() if k not in TIMING} for row in rows]


@pytest.mark.slow
def test_localcluster_equals_the_serial_run(tmp_path):
    spec = parse_spec(SPEC)
    serial = run_study(spec, tmp_path / "serial", workers=0, progress=False)
    parallel = run_study(spec, tmp_path / "dask", workers=2, progress=False,
                         dashboard_address="127.0.0.1:0")
    a, b = read_results(serial).to_pylist(), read_results(parallel).to_pylist()
    assert len(a) == len(expand(spec)) == 6
    assert without_timing(a) == without_timing(b)  # bitwise: same floats
    workers = {row["worker"] for row in b}
    assert all(w.startswith("tcp://127.0.0.1:") for w in workers)
    assert {row["worker"] for row in a} == {None}
    info = json.loads((parallel / "study.json").read_text())
    assert info["executor"] == "dask" and info["workers"] == 2 and info["failed"] == 0


@pytest.mark.slow
def test_a_killed_worker_loses_no_finished_case(tmp_path):
    spec = parse_spec(SPEC.replace("samples = 3", "samples = 5"))
    total = len(expand(spec))
    out = tmp_path / "study"
    kill = {}

    with dask_client(2, dashboard_address="127.0.0.1:0") as client:
        assert set(client.run(sigint_ignored).values()) == {True}  # the driver decides
        threads = client.run(lambda: {name: os.environ.get(name) for name in (
            "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")})
        assert all(set(env.values()) == {"1"} for env in threads.values())  # one BLAS thread

        def kill_a_busy_worker():
            # once a case is stored, kill a worker that is running one (nanny restarts it)
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                if len(list((out / "cases").glob("[!.]*.json"))) >= 1:
                    busy = [w for w, keys in client.processing().items() if keys]
                    if busy:
                        kill["stored"] = {p.stem for p in (out / "cases").glob("[!.]*.json")}
                        kill["worker"] = busy[0]
                        kill["pid"] = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                        os.kill(kill["pid"], signal.SIGKILL)
                        return
                time.sleep(0.05)

        killer = threading.Thread(target=kill_a_busy_worker, daemon=True)
        killer.start()
        run_study(spec, out, scheduler=client.cluster.scheduler_address, progress=False)
        killer.join(timeout=5)
        assert "pid" in kill, "no worker was killed"
        with pytest.raises(OSError):  # the process is really gone
            for _ in range(50):
                os.kill(kill["pid"], 0)
                time.sleep(0.1)
    rows = read_results(out).to_pylist()
    assert len(rows) == total and {r["status"] for r in rows} == {"ok"}
    assert kill["stored"] <= {r["case_id"] for r in rows}
    info = json.loads((out / "study.json").read_text())
    assert info["complete"] is True and info["failed"] == 0 and info["ran_now"] == total
    assert len({r["worker"] for r in rows}) >= 2
