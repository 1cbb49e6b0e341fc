"""The disk cache of compiled loops and the C compiler that fills it.

`cache_root()` is $ADAPTIVE_TRACKING_CACHE_DIR, else $XDG_CACHE_HOME/adaptive_tracking/compiled,
else ~/.cache/adaptive_tracking/compiled. Each entry is one directory named by the structure key
(`loop.structure_key`) holding loop.c, loop.so and meta.json. Entries are safe to delete at any
time: the next run rebuilds them. `compile_into_cache` writes into a temporary directory next
to the entry and renames it into place, so concurrent builders never leave a half-written entry
(the loser of the race removes its copy and uses the winner's).

The compiler: $ADAPTIVE_TRACKING_COMPILER (a program, or "none" for CasADi's interpreter), else
$CC, cc or gcc on PATH.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca

from adaptive_tracking.io.disk_cache import CACHE_ENVIRONMENT  # noqa: F401 (its name here)
from adaptive_tracking.io.disk_cache import cache_root as _shared_cache_root

COMPILER_ENVIRONMENT = "ADAPTIVE_TRACKING_COMPILER"
# -march=native: 1.5-1.8x faster loops on this machine (the generated code is long straight
# lines of scalar arithmetic the vector units take well); the CPU is part of the cache key.
# -O1, not -O2: a cold build is what a user of the default backend waits for, once per
# structure. When the panda loop was one 46,000-line function, -O1 took 5.8 s of gcc CPU against
# 10.7 s for 8 % of run time; with the RK4 stage and the plant's slope as never-inlined
# functions (loop.build_functions) it is 4.3 s of gcc, 4.9 s in all, and -O2 would add ~0.4 s.
COMPILER_FLAGS = ("-O1", "-march=native", "-shared", "-fPIC")
FUNCTION_NAMES = ("at_step", "at_chunk", "at_lyapunov")


def cache_root() -> Path:
    """Where compiled loops are kept (module docstring; the lookup is shared with the model
    structure cache, `adaptive_tracking.io.disk_cache`)."""
    return _shared_cache_root("compiled")


def cpu_fingerprint() -> str:
    """What -march=native depends on: the CPU's model name and flags (/proc/cpuinfo), else
    the platform's machine name."""
    import hashlib
    import platform

    try:
        with open("/proc/cpuinfo") as cpuinfo:
            lines = [line for line in cpuinfo
                     if line.startswith(("model name", "flags", "Features", "CPU part"))]
    except OSError:
        lines = []
    text = platform.machine() + "".join(sorted(set(lines)))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def find_compiler() -> str | None:
    """The C compiler to use: $ADAPTIVE_TRACKING_COMPILER ("none": CasADi's interpreter, as
    the tests use to check many structures quickly), else $CC, cc, gcc; None if there is none."""
    chosen = os.environ.get(COMPILER_ENVIRONMENT)
    if chosen:
        return None if chosen.lower() == "none" else shutil.which(chosen)
    for candidate in (os.environ.get("CC"), "cc", "gcc"):
        if candidate and shutil.which(candidate):
            return shutil.which(candidate)
    return None


def load(directory: Path, names=FUNCTION_NAMES) -> tuple[ca.Function, ...]:
    """The functions `names` of the entry's library (the loop's three by default)."""
    library = str(directory / "loop.so")
    return tuple(ca.external(name, library) for name in names)


def compile_into_cache(functions: dict[str, ca.Function], compiler: str, root: Path, key: str,
                       backend_version: int) -> Path:
    """Generate C, compile it in a temporary directory under `root`, rename it to root/key."""
    root.mkdir(parents=True, exist_ok=True)
    target = root / key
    staging = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=root))
    try:
        generator = ca.CodeGenerator("loop.c")
        for function in functions.values():
            generator.add(function)
        generator.generate(str(staging) + os.sep)
        result = subprocess.run(
            [compiler, *COMPILER_FLAGS, "-o", str(staging / "loop.so"), str(staging / "loop.c"),
             "-lm"], capture_output=True, text=True, check=False)
        if result.returncode != 0:
            raise RuntimeError(f"{compiler} failed: {result.stderr.strip()[:500]}")
        (staging / "meta.json").write_text(json.dumps(
            {"key": key, "backend_version": backend_version, "casadi": ca.__version__,
             "compiler": compiler, "flags": list(COMPILER_FLAGS), "created": time.time()}))
        try:
            os.rename(staging, target)
        except OSError:
            if not (target / "loop.so").is_file():
                # a damaged entry (its library deleted by hand): replace it
                shutil.rmtree(target, ignore_errors=True)
                os.rename(staging, target)
            else:
                shutil.rmtree(staging, ignore_errors=True)  # another builder won: use theirs
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return target
