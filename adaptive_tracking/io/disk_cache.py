"""Where the package keeps what it derives once per machine, and a small store of numpy arrays.

Roots (`cache_root(kind)`): $ADAPTIVE_TRACKING_CACHE_DIR when set (the compiled loops directly
in it, as before, every other kind in a sub-folder named after it), else
$XDG_CACHE_HOME/adaptive_tracking/KIND, else ~/.cache/adaptive_tracking/KIND. Kinds: "compiled"
(the compiled backend's loops, `adaptive_tracking.compiled.cache`), "structure" (each model's
base-parameter selection, `adaptive_tracking.model.structure_cache`), "placement" (placements of
repeated scenarios, `adaptive_tracking.scenario.placement_cache`), "meshes" (a replay's mesh
buffers, `adaptive_tracking.viz.meshes`) and "visuals" (a URDF's visual geometry model,
`adaptive_tracking.viz.visual_cache`).

`ArrayStore`: one `.npz` file per key, written to a temporary file in the same folder and renamed
into place (a reader never sees half a file; concurrent writers of one key write the same
content, the last rename wins). Everything is safe to delete at any time. A store never fails
its caller: an entry that cannot be read (corrupt, truncated, from another format) is reported
as missing, and one that cannot be written (read-only home) is skipped.
"""

from __future__ import annotations

import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

CACHE_ENVIRONMENT = "ADAPTIVE_TRACKING_CACHE_DIR"


def cache_root(kind: str = "compiled") -> Path:
    """The folder of one kind of cache entries (module docstring)."""
    override = os.environ.get(CACHE_ENVIRONMENT)
    if override:
        return Path(override) if kind == "compiled" else Path(override) / kind
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "adaptive_tracking" / kind


class ArrayStore:
    """Named sets of arrays kept as ROOT/KEY.npz (module docstring). `root` is read when used,
    so a changed environment (tests) takes effect at once."""

    def __init__(self, kind: str) -> None:
        self.kind = kind

    @property
    def root(self) -> Path:
        return cache_root(self.kind)

    def path(self, key: str) -> Path:
        return self.root / f"{key}.npz"

    def load(self, key: str) -> dict[str, np.ndarray] | None:
        """The arrays stored under `key`, or None when there is no readable entry."""
        try:
            with np.load(self.path(key), allow_pickle=False) as archive:
                return {name: archive[name] for name in archive.files}
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
            return None

    def store(self, key: str, arrays: dict[str, np.ndarray]) -> Path | None:
        """Write `arrays` under `key` atomically; returns the path, or None if it could not be
        written (the caller goes on without the cache)."""
        staging = None
        try:
            root = self.root
            root.mkdir(parents=True, exist_ok=True)
            handle, staging = tempfile.mkstemp(prefix=f".{key}.", suffix=".npz", dir=root)
            with os.fdopen(handle, "wb") as stream:
                np.savez(stream, **arrays)
            os.replace(staging, self.path(key))
            return self.path(key)
        except OSError:
            if staging is not None:
                try:
                    os.unlink(staging)
                except OSError:
                    pass
            return None
