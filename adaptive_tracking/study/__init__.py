"""Studies: Monte-Carlo comparisons of the controllers over drawn payloads, tools, parameter
errors, friction, disturbances, cameras and gains, run serially or on Dask, stored as one
columnar table (DIR/results.parquet, one row per case).

    from adaptive_tracking.study import load_spec, expand, run_study, read_results
    spec = load_spec("benchmarks/studies/payload-and-friction.toml")
    cases = expand(spec)                     # StudyCase list: seeds, factors, content hashes
    run_study(spec, "out/study", workers=2)  # LocalCluster of 2 processes; 0: in this process
    table = read_results("out/study")        # pyarrow.Table (table.to_pandas() with pandas)

One module per concern, each importing only those before it:
    factors        the distributions and the ScenarioConfig field each factor sets
    spec           the TOML spec parsed and validated into a StudySpec
    cases          expansion into StudyCases: deterministic seeds, pairing, content hashes
    execution      run_case(case) -> row (the `run` machinery, models cached per process)
    store          DIR: case files, results.parquet, spec.toml, study.json, refusals and lock
    progress       the progress bar (done, running, failed)
    dask_executor  LocalCluster or an existing scheduler, futures with retries
    worker_setup   the LocalCluster workers' preload (they leave Ctrl-C to the driver)
    runner         run_study: all of it, interrupts and --resume included
"""

from adaptive_tracking.study.cases import StudyCase, expand
from adaptive_tracking.study.execution import run_case
from adaptive_tracking.study.runner import run_study
from adaptive_tracking.study.spec import StudySpec, load_spec, parse_spec
from adaptive_tracking.study.store import read_results

__all__ = ["StudyCase", "StudySpec", "expand", "load_spec", "parse_spec", "read_results",
           "run_case", "run_study"]
