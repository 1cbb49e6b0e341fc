"""A study's directory, an incremental store that a killed driver or worker cannot corrupt:

    DIR/cases/<case_id>.json   one per finished case ({"case_id", "definition", "row"}),
                               written atomically by the driver the moment the case finishes
    DIR/results.parquet        one row per finished case of the current spec, rebuilt
                               atomically from the case rows as results come in and at the end
    DIR/spec.toml              the spec as read (the marker of a study directory)
    DIR/study.json             meta: spec hash, library version, counts, timings

so every file in DIR is whole at every moment and `--resume` runs only the cases whose file is
missing (case files of other specs stay, out of results.parquet). A non-empty DIR is refused
unless --resume or --overwrite (replace it whole when the study starts); a lock beside DIR
refuses a second study writing it at once (`adaptive_tracking.io.outputs`).
"""

from __future__ import annotations

import json
from pathlib import Path

from adaptive_tracking.exceptions import OutputError
from adaptive_tracking.io.outputs import CaseFileStore
from adaptive_tracking.study.execution import IDENTITY_COLUMNS

CASES_DIRNAME = "cases"
RESULTS_NAME = "results.parquet"
SPEC_NAME = "spec.toml"
META_NAME = "study.json"


def normalized(row: dict) -> dict:
    """`row` as its case file holds it (a JSON round trip: NaN and inf become None), so a row
    read back from disk and one just computed give the same table."""
    from adaptive_tracking.io.jsonsafe import json_safe

    return json.loads(json.dumps(json_safe(row)))


class StudyStore(CaseFileStore):
    """The files of one study directory (module docstring)."""

    cases_dirname = CASES_DIRNAME

    @staticmethod
    def is_store(path) -> bool:
        path = Path(path)
        return (path / CASES_DIRNAME).is_dir() and (path / SPEC_NAME).is_file()

    def case_path(self, case_id: str) -> Path:
        return self.cases_dir / f"{case_id}.json"

    def save(self, case, row: dict) -> dict:
        """Write the case file of a finished case; returns the row as stored."""
        from adaptive_tracking.io.outputs import atomic_write_text
        from adaptive_tracking.study.cases import case_definition

        row = normalized(row)
        record = {"case_id": case.case_id, "definition": case_definition(case.config),
                  "row": row}
        atomic_write_text(self.case_path(case.case_id), json.dumps(record, indent=1) + "\n")
        return row

    def _row_of(self, record: dict, stem: str) -> dict:
        row = record["row"]
        if (record["case_id"] != stem or not isinstance(row, dict)
                or set(IDENTITY_COLUMNS) - set(row) or row["case_id"] != stem):
            raise ValueError("not a study case")
        return row

    def write_results(self, cases, rows: dict[str, dict]) -> Path:
        """results.parquet of the finished `cases` (in case order), written atomically."""
        import pyarrow.parquet as pq

        from adaptive_tracking.io.outputs import atomic_path

        finished = [rows[case.case_id] for case in cases if case.case_id in rows]
        factor_order = list(cases[0].factor_columns()) if cases else []
        table = results_table(finished, factor_order)
        path = self.root / RESULTS_NAME
        with atomic_path(path) as temporary:
            pq.write_table(table, temporary)
        return path

    def write_spec(self, text: str) -> Path:
        from adaptive_tracking.io.outputs import atomic_write_text

        return atomic_write_text(self.root / SPEC_NAME, text)

    def write_meta(self, meta: dict) -> Path:
        from adaptive_tracking.io.jsonsafe import json_safe
        from adaptive_tracking.io.outputs import atomic_write_text

        return atomic_write_text(self.root / META_NAME,
                                 json.dumps(json_safe(meta), indent=2) + "\n")



def results_table(rows: list[dict], factor_order: list[str] | None = None):
    """A pyarrow Table of study rows: the identity columns, the factor columns (in
    `factor_order`, then any others), then the metric columns sorted by name. A column whose
    values pyarrow cannot type as one kind is written as strings (JSON for non-strings)."""
    import pyarrow as pa

    names: dict[str, None] = dict.fromkeys(IDENTITY_COLUMNS)
    present = {key for row in rows for key in row}
    names.update(dict.fromkeys(n for n in (factor_order or []) if n in present))
    names.update(dict.fromkeys(sorted(k for k in present if k.startswith("factor."))))
    names.update(dict.fromkeys(sorted(present - set(names))))
    columns = {}
    for name in names:
        values = [row.get(name) for row in rows]
        try:
            columns[name] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            columns[name] = pa.array([v if v is None or isinstance(v, str) else json.dumps(v)
                                      for v in values], type=pa.string())
    if not rows:  # an empty table still has its identity columns, typed
        columns = {name: pa.array([], type=pa.string()) for name in IDENTITY_COLUMNS}
    return pa.table(columns)


def read_results(out):
    """DIR/results.parquet as a pyarrow Table (OutputError when DIR holds none)."""
    import pyarrow.parquet as pq

    path = Path(out) / RESULTS_NAME
    if not path.is_file():
        raise OutputError(f"{out} holds no {RESULTS_NAME}: run `adaptive-tracking study SPEC.toml "
                          f"--out {out}` first")
    return pq.read_table(path)


# --------------------------------------------------------------------------- the directory


def check_study_target(out, resume: bool = False, overwrite: bool = False,
                       lock_held: bool = False) -> None:
    """Refuse an --out a study cannot use, before any case runs and creating nothing (one line,
    OutputError; `outputs.check_case_store_target`)."""
    from adaptive_tracking.io.outputs import check_case_store_target

    check_case_store_target(out, resume, overwrite, lock_held, "study", StudyStore,
                            f"no {SPEC_NAME} and {CASES_DIRNAME}/")


def open_store(out, resume: bool = False, overwrite: bool = False):
    """The study store of `out`, a context manager yielding the StudyStore
    (`outputs.open_case_store`: refusals first, the lock, DIR and DIR/cases prepared, an
    --overwrite replacing the old directory whole; a store this call created that kept no
    case is removed again)."""
    from adaptive_tracking.io.outputs import open_case_store

    return open_case_store(out, check_study_target, StudyStore, resume, overwrite, CASES_DIRNAME)
