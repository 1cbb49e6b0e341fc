"""Outputs that are whole or absent: atomic files, output-directory transactions, and signals
turned into exceptions, shared by `run`, `paper`, `bench` and `study`.

Files.
    atomic_write_text(path, text) / atomic_write_bytes(path, data) write a temporary sibling,
    fsync it and `os.replace` it over `path`, so a reader (or a crash) sees the old file or the
    new one, never half of one. `atomic_path(path)` is the same for writers that want a path
    (numpy's savez, matplotlib's savefig, the replay writer): it yields a temporary name in the
    same directory with the same suffix and puts it in place when the block ends without error.

Directories.
    `OutputDirectory(final, overwrite=False, what="--out")` is a transaction over one output
    directory:

        with OutputDirectory(args.out, args.overwrite) as directory:
            (directory.path / "metrics.json").write_text(...)   # directory.path: the staging dir

    Refusals come first and create nothing: the constructor refuses (OutputError, one line) a
    target that another process is writing, is a file, lies under a file, has a parent in
    which nothing can really be created (`write_probe`: a real attempt, so a read-only file
    system is caught for root too), is a mount point (a rename cannot replace it), or is a
    non-empty directory without `overwrite`. On entering, a lock
    (`.<name>.lock` beside the target, flock) refuses a second concurrent writer that passed
    those checks at the same moment, and the work goes into a hidden sibling
    `.<name>.partial-<pid>`. On success that sibling is renamed into place; with `overwrite` the
    old directory is renamed aside first and removed after, so the target is always the old run
    or the new one, never a mix. On an error or an interrupt the target is left as it was and
    whatever was computed is kept in `<name>.incomplete` (replacing an older one); `kept` and
    `message` say so and the message is printed as one line (a later success at the same target
    removes that `.incomplete`, now superseded). If nothing was written (a refusal
    raised inside the block) nothing is kept and no folder is left behind, not even the parents
    the transaction created.

Signals.
    `Interrupted` is the KeyboardInterrupt that `sigterm_as_interrupt()` raises on SIGTERM; its
    `exit_code` is 128 + the signal number (143), and `interrupt_exit_code(error)` gives 130 for
    a plain Ctrl-C. `deferred_signals()` holds SIGINT/SIGTERM for a few milliseconds of renames
    so an interrupt cannot fall between "old directory moved aside" and "new one moved in";
    `import_guarded()` protects a slow import that swallows interrupts without making SIGTERM
    wait for it.
    `forget_caught_interrupt()` works around a CPython quirk that turns a handled Ctrl-C into
    death by SIGINT under `python -m` (call it before returning 130).

This module is long because whole-or-absent outputs need their refusals, the lock, the
staging and the recovery of a killed writer's leftovers in one place, with the signal
handling that protects the renames.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import secrets
import shutil
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

from adaptive_tracking.exceptions import OutputError

INCOMPLETE_SUFFIX = ".incomplete"
_HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM)


# --------------------------------------------------------------------------- signals


class Interrupted(KeyboardInterrupt):
    """A termination signal (SIGTERM) raised as an exception, so `finally` blocks and output
    transactions run as they do for Ctrl-C. A KeyboardInterrupt, so code that cleans up on
    Ctrl-C cleans up on SIGTERM too; `exit_code` is the shell's 128 + signal number."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.exit_code = 128 + signum


def interrupt_exit_code(error: BaseException) -> int:
    """130 for Ctrl-C (KeyboardInterrupt), 128 + N for an `Interrupted` by signal N."""
    return getattr(error, "exit_code", 128 + signal.SIGINT)


def interrupt_name(error: BaseException) -> str:
    """'SIGTERM' for an `Interrupted` by SIGTERM, else 'SIGINT'."""
    signum = getattr(error, "signum", signal.SIGINT)
    return signal.Signals(signum).name


def forget_caught_interrupt() -> None:
    """Call after handling a KeyboardInterrupt, before returning an exit code.

    CPython (3.11, 3.12) remembers a KeyboardInterrupt that ended any string `exec`/`eval`
    (dataclasses and namedtuple build their methods that way, so any import can be one) even
    when a caller caught it, and `python -m` then ends the process by SIGINT instead of with
    the code it returned (-2 for subprocess, where 130 was returned). That flag is cleared at
    the start of every string eval, so one empty eval here clears it. An interrupt that is
    really left unhandled is still flagged afterwards by the interpreter's own check."""
    exec("None")  # noqa: S102 - a constant string, see above


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises `Interrupted(SIGTERM)` (the previous handler comes back
    after). Python's default would end the process at once, skipping every `finally`, which
    is how a terminated bench left its workers behind. A no-op outside the main thread."""
    if not _in_main_thread():
        yield
        return

    def on_sigterm(signum, frame):
        raise Interrupted(signum)

    previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def deferred_signals(reraise: bool = True, signals=_HELD_SIGNALS) -> Iterator[None]:
    """Hold SIGINT and SIGTERM for the block (keep it to milliseconds: renames, a small write).

    A signal that arrives meanwhile is delivered to the previous handler when the block ends
    (`reraise=True`), or dropped (`reraise=False`: for the clean-up after a first interrupt,
    when the process is stopping anyway and a second Ctrl-C must not cut the clean-up short).
    Handlers can only be set in the main thread; elsewhere the block runs unprotected."""
    if not _in_main_thread():
        yield
        return
    received: list[int] = []

    def hold(signum, frame):
        received.append(signum)

    previous = {signum: signal.signal(signum, hold) for signum in signals}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if received and reraise:
            signum = received[0]
            handler = previous[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(signum)
            # SIG_IGN: the signal was to be ignored anyway


@contextlib.contextmanager
def import_guarded() -> Iterator[None]:
    """For importing a module that swallows KeyboardInterrupt (trimesh, under yourdfpy, wraps
    its optional imports in `except BaseException`), which takes a second or more: SIGINT is
    held until the import ends (a Ctrl-C in a notebook must not leave the module half
    imported), while a SIGTERM that `sigterm_as_interrupt` turns into an exception is raised at
    once (the process is ending and must not wait for the import) and raised again when the
    import returns if the import swallowed it. A SIGTERM left at its default ends the process
    at once anyway."""
    if not _in_main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGTERM)
    if not callable(previous):
        with deferred_signals(signals=(signal.SIGINT,)):
            yield
        return
    received: list[int] = []

    def on_sigterm(signum, frame):
        received.append(signum)
        previous(signum, frame)

    signal.signal(signal.SIGTERM, on_sigterm)
    try:
        with deferred_signals(signals=(signal.SIGINT,)):
            yield
    finally:
        signal.signal(signal.SIGTERM, previous)
    if received:  # the import swallowed it: raise it now
        previous(received[0], None)


# --------------------------------------------------------------------------- files


def _temporary_sibling(path: Path, label: str) -> Path:
    # Hidden (the run browser and the bench store skip dot names), unique per process and call,
    # and with the target's suffix: np.savez appends ".npz" and savefig picks the format from it.
    token = f"{os.getpid()}-{secrets.token_hex(3)}"
    return path.with_name(f".{path.stem}.{label}-{token}{path.suffix}")


def _fsync_path(path: Path, directory: bool = False) -> None:
    flags = os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0)
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    except OSError as error:
        # Some file systems refuse fsync on a directory; the rename is still atomic there.
        if not directory or error.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EBADF):
            raise
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path) -> Iterator[Path]:
    """Yield a temporary path beside `path` (same directory, same suffix) for a writer that
    takes a file name; when the block ends without error the file is fsynced and renamed over
    `path`. On an error or interrupt the temporary file is removed and `path` is untouched."""
    path = Path(path)
    temporary = _temporary_sibling(path, "tmp")
    try:
        yield temporary
        _fsync_path(temporary)
        with deferred_signals():
            os.replace(temporary, path)
        _fsync_path(path.parent, directory=True)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            temporary.unlink()
        raise


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write `data` to `path` atomically (temporary sibling, fsync, rename); returns the path."""
    path = Path(path)
    with atomic_path(path) as temporary:
        fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
    return path


def atomic_write_text(path, text: str, encoding: str = "utf-8") -> Path:
    """Write `text` to `path` atomically (temporary sibling, fsync, rename); returns the path."""
    return atomic_write_bytes(path, text.encode(encoding))


# --------------------------------------------------------------------------- checks


def _is_ancestor_or_same(candidate: Path, path: Path) -> bool:
    return candidate == path or candidate in path.parents


def _is_cwd_or_ancestor(path: Path) -> bool:
    cwd = Path(os.path.realpath(Path.cwd()))
    return _is_ancestor_or_same(Path(os.path.realpath(path)), cwd)


def _entries(directory: Path, what: str, shown: Path) -> list[str]:
    try:
        return sorted(entry.name for entry in directory.iterdir())
    except OSError as error:
        raise OutputError(f"{what} {shown} cannot be read ({error.strerror})") from None


def write_probe(directory: Path) -> str | None:
    """None if a directory can really be created (and removed) in `directory`, else why not
    ("Read-only file system", "Permission denied"). A real attempt, not os.access: it also
    catches what permission bits do not say (a read-only mount for root, a full disk)."""
    if not os.access(directory, os.W_OK | os.X_OK):
        return "read-only?"
    try:
        probe = tempfile.mkdtemp(prefix=".adaptive-tracking-write-probe-", dir=directory)
    except OSError as error:
        return error.strerror or type(error).__name__
    with contextlib.suppress(OSError):
        os.rmdir(probe)
    return None


def check_target(final, overwrite: bool = False, what: str = "--out",
                 existing_ok: bool = False, lock_held: bool = False) -> None:
    """Refuse, with one line naming the path and the fix, an output directory that cannot be
    written: one another process is writing (unless `lock_held`: the caller holds its lock),
    a file, a path under a file, an unwritable or read-only parent, a broken symbolic link,
    or (unless `overwrite` or `existing_ok`) a directory that already holds files.
    Creates nothing."""
    shown = Path(final)
    target = Path(os.path.abspath(shown))
    if not lock_held:
        # First, so that a run still being written is reported as such, not as "already holds".
        OutputLock(shown, what).refuse_if_held()
    if shown.is_symlink() and not shown.exists():
        raise OutputError(f"{what} {shown} is a broken symbolic link: remove it or choose "
                          f"another {what}")
    if target.exists():
        if not target.is_dir():
            raise OutputError(f"{what} {shown} is a file, not a directory: choose another {what}")
        real = Path(os.path.realpath(target))
        entries = _entries(real, what, shown)
        if entries and not (overwrite or existing_ok):
            listed = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
            raise OutputError(f"{what} {shown} already holds {len(entries)} file(s) ({listed}): "
                              f"use --overwrite to replace it, or choose another {what}")
        if overwrite and entries:
            protected = [Path(os.path.realpath(Path.cwd())), Path.home().resolve()]
            if real == Path(real.anchor) or any(_is_ancestor_or_same(real, p) for p in protected):
                raise OutputError(f"{what} {shown} is the current or home directory or one of "
                                  f"their parents: --overwrite will not replace it; choose "
                                  f"another {what}")
        if os.path.ismount(real) and (overwrite or not existing_ok):
            # a transaction renames its staging directory (or the old one) over the target
            raise OutputError(f"{what} {shown} is a mount point, which a rename cannot "
                              f"replace: choose a directory inside it, e.g. {shown / 'run'}")
        if existing_ok:  # a case store writes into the directory itself
            problem = write_probe(real)
            if problem is not None:
                raise OutputError(f"{what} {shown} is not writable ({problem}): choose "
                                  f"another {what}")
        parent = real.parent
        problem = write_probe(parent)
        if problem is not None:
            raise OutputError(f"{what} {shown}: its parent {parent} is not writable "
                              f"({problem}): choose another {what}")
        return
    # Not there yet: the nearest existing ancestor must be a writable directory.
    ancestor = target.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputError(f"{what} {shown}: {ancestor} is a file, so no directory can be created "
                          f"under it; choose another {what}")
    problem = write_probe(ancestor)
    if problem is not None:
        raise OutputError(f"{what} {shown}: {ancestor} is not writable ({problem}): choose "
                          f"another {what}")


def output_error_from(what: str, shown: Path, action: str, error: OSError) -> OutputError:
    """The one-line OutputError for an OSError met while preparing or moving outputs."""
    reason = error.strerror or type(error).__name__
    where = f" ({error.filename})" if error.filename else ""
    return OutputError(f"{what} {shown}: cannot {action}: {reason}{where}")


def make_parents(directory: Path, what: str = "--out", shown: Path | None = None) -> list[Path]:
    """mkdir -p `directory`; returns the directories it created, outermost first (so a caller
    that ends up writing nothing can remove them again). OSError becomes OutputError."""
    created: list[Path] = []
    missing = []
    here = directory
    while not here.exists():
        missing.append(here)
        here = here.parent
    try:
        for path in reversed(missing):
            path.mkdir()
            created.append(path)
    except FileExistsError:
        pass  # made meanwhile by someone else: fine
    except OSError as error:
        remove_empty(created)
        raise output_error_from(what, shown or directory, "create its parent", error) from None
    return created


def remove_empty(directories: list[Path]) -> None:
    """rmdir each directory of `directories` that is empty, innermost first."""
    for path in reversed(directories):
        with contextlib.suppress(OSError):
            path.rmdir()


# --------------------------------------------------------------------------- lock


class OutputLock:
    """An exclusive, non-blocking flock on `.<name>.lock` beside an output directory: a second
    process writing the same target is refused with one line instead of mixing its files in.
    The lock file holds the owner's pid (for the message) and is removed on release."""

    def __init__(self, final, what: str = "--out") -> None:
        self.shown = Path(final)
        target = Path(os.path.realpath(os.path.abspath(final)))
        self.path = target.parent / f".{target.name}.lock"
        self.what = what
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def _refusal(self, fd: int) -> OutputError:
        owner = os.pread(fd, 32, 0).decode(errors="replace").strip()
        by = f" (pid {owner})" if owner.isdigit() else ""
        return OutputError(f"{self.what} {self.shown} is being written by another "
                           f"adaptive-tracking process{by}: wait for it to finish or choose "
                           f"another {self.what}")

    def refuse_if_held(self) -> None:
        """Raise the one-line refusal if another process holds the lock now; creates nothing
        (a probe with a shared lock, which an exclusive holder makes fail)."""
        try:
            fd = os.open(self.path, os.O_RDONLY | os.O_CLOEXEC)
        except OSError:
            return  # no lock file (or no parent): nobody is writing
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            raise self._refusal(fd) from None
        finally:
            os.close(fd)  # closing drops the probe's shared lock

    def acquire(self) -> OutputLock:
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as error:
                raise output_error_from(self.what, self.shown, "create its lock file", error) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                refusal = self._refusal(fd)
                os.close(fd)
                raise refusal from None
            # The previous owner unlinks the file on release; if that happened between our
            # open and our flock we hold a lock on a file nobody else will see: start again.
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            self._fd = fd
            return self

    def release(self) -> None:
        if self._fd is None:
            return
        # Unlink while still holding the lock, so a waiting process re-opens a fresh file.
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


# --------------------------------------------------------------------------- transaction


def recover_leftovers(target: Path) -> None:
    """Call holding the target's lock: nobody else writes it then, so its dot-siblings are
    leftovers of a killed process (SIGKILL, power loss). An `.<name>.old-*` with no target is
    the previous output, caught between the two renames of an overwrite: put it back. Drop
    staging (`.partial-*`) and half-removed (`.stale-incomplete-*`) directories."""
    parent, name = target.parent, target.name
    olds = sorted(parent.glob(f".{name}.old-*"))
    if olds and not target.exists():
        os.rename(olds.pop(), target)
    stale = [*parent.glob(f".{name}.partial-*"), *parent.glob(f".{name}.stale-incomplete-*")]
    for leftover in olds + sorted(stale):
        remove_tree(leftover)


def _stderr_line(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def remove_tree(path: Path) -> None:
    """Remove a directory tree or a file, whichever `path` is (missing is fine)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def remove_atomic_leftovers(*directories: Path) -> None:
    """Drop the temporary files of atomic writes cut short by SIGKILL or a power loss."""
    for directory in directories:
        for path in Path(directory).glob(".*.tmp-*"):
            with contextlib.suppress(OSError):
                path.unlink()


class CaseFileStore:
    """One file per finished case in DIR/cases/ (`bench`, `study`): the directory, the
    leftovers of cut-short atomic writes, and reading the case files back. A subclass says what
    a valid record is (`_row_of`) and how its cases are written."""

    cases_dirname = "cases"

    def __init__(self, root: Path, fresh: bool = False) -> None:
        self.root = Path(root)
        self.cases_dir = self.root / self.cases_dirname
        self.fresh = fresh  # created by this run (removed again if it keeps nothing)

    def _row_of(self, record: dict, stem: str) -> dict:
        """The row a case file's parsed `record` holds, or ValueError/KeyError/TypeError when it
        is not a whole case of this store (its name is `stem`.json)."""
        raise NotImplementedError

    def load(self) -> tuple[dict[str, dict], list[Path]]:
        """({file stem: row} of every readable case file, [unreadable files]). Hidden files
        (the temporary names of atomic writes) are not cases."""
        import json

        rows, unreadable = {}, []
        if not self.cases_dir.is_dir():
            return rows, unreadable
        for path in sorted(self.cases_dir.glob("*.json")):
            if path.name.startswith("."):
                continue
            try:
                rows[path.stem] = self._row_of(json.loads(path.read_text()), path.stem)
            except (OSError, ValueError, KeyError, TypeError):
                unreadable.append(path)
        return rows, unreadable

    def remove_leftovers(self) -> None:
        """Temporary files of atomic writes cut short by SIGKILL or a power loss."""
        remove_atomic_leftovers(self.root, self.cases_dir)


def check_case_store_target(out, resume: bool, overwrite: bool, lock_held: bool, kind: str,
                            store_class, marker: str) -> None:
    """Refuse an --out that a `kind` ("bench", "study") cannot use, before any case runs and
    creating nothing (one line): `check_target`'s refusals, --resume with --overwrite, a
    non-empty DIR that is not a `store_class` store under --resume (`marker` says what such a
    store holds), and a store without --resume or --overwrite."""
    from adaptive_tracking.exceptions import ParameterError

    if resume and overwrite:
        raise ParameterError(f"--resume continues a {kind} and --overwrite replaces it: choose one")
    check_target(out, overwrite=overwrite, what="--out", existing_ok=True, lock_held=lock_held)
    target = Path(out)
    if overwrite or not target.is_dir() or not any(target.iterdir()):
        return
    if store_class.is_store(target):
        if not resume:
            count = len(store_class(target).load()[0])
            raise OutputError(f"--out {out} already holds a {kind} ({count} finished case(s)): "
                              f"use --resume to run only the missing cases, or --overwrite to "
                              f"replace it")
        return
    if resume:
        raise OutputError(f"--out {out} holds files but no {kind} ({marker}) to resume: choose "
                          f"another --out, or --overwrite to replace it")
    check_target(out, what="--out", lock_held=True)  # the generic "already holds" refusal


@contextlib.contextmanager
def open_case_store(out, check: Callable, make_store: Callable, resume: bool = False,
                    overwrite: bool = False, cases_dirname: str = "cases"):
    """The incremental store of `bench` and `study`: a directory whose `cases_dirname`/ gets
    one file per finished case. `check(out, resume, overwrite, lock_held=...)` refuses (one
    line) an --out the caller cannot use, before anything is created and again under the lock;
    then DIR and DIR/cases are prepared (with `overwrite`: the old directory is replaced whole,
    by rename aside + remove) and `make_store(target, fresh=...)` is yielded. On the way out the
    lock is released, and a store this call created that kept no case is removed again with the
    parents it created (the store's `load()` says what it kept)."""
    check(out, resume, overwrite)
    target = Path(os.path.realpath(os.path.abspath(out)))
    created = make_parents(target.parent, "--out", Path(out))
    lock = OutputLock(out)
    store = None
    try:
        lock.acquire()
        recover_leftovers(target)
        check(out, resume, overwrite, lock_held=True)  # again, under the lock
        fresh = not target.exists()
        try:
            with deferred_signals():
                aside = None
                if overwrite and target.exists() and any(target.iterdir()):
                    aside = target.with_name(f".{target.name}.old-{os.getpid()}")
                    os.rename(target, aside)
                    fresh = True
                target.mkdir(exist_ok=True)
                (target / cases_dirname).mkdir(exist_ok=True)
            if aside is not None:
                remove_tree(aside)
        except OSError as error:
            raise output_error_from("--out", Path(out), "prepare it", error) from None
        store = make_store(target, fresh=fresh)
        store.remove_leftovers()
        yield store
    finally:
        with deferred_signals():  # never leave the lock or an empty store half cleaned up
            if store is not None and store.fresh and not store.load()[0]:
                remove_tree(target)
                remove_empty(created)
            elif store is None:
                remove_empty(created)
            lock.release()


class OutputDirectory:
    """A transaction over one output directory (module docstring): refusals before any work,
    a lock against a concurrent writer, a staging sibling renamed into place on success, and
    what was computed kept in `<name>.incomplete` on failure.

    Attributes: `final` (the target as given), `path` (where to write while inside the block),
    `committed` (True once the outputs are in place), `kept` (the `.incomplete` directory after
    a failure that had written something, else None) and `message` (the line printed then)."""

    def __init__(self, final, overwrite: bool = False, what: str = "--out",
                 echo: Callable[[str], None] | None = _stderr_line) -> None:
        self.final = Path(final)
        self.overwrite = overwrite
        self.what = what
        self.echo = echo
        self._target = Path(os.path.realpath(os.path.abspath(self.final)))
        self._lock = OutputLock(self.final, what)
        self._created: list[Path] = []
        self._staging: Path | None = None
        self.committed = False
        self.kept: Path | None = None
        self.message: str | None = None
        check_target(self.final, overwrite=overwrite, what=what)

    # Names of the siblings, all beside the target so every rename stays on one file system.
    @property
    def incomplete_path(self) -> Path:
        return self._target.with_name(self._target.name + INCOMPLETE_SUFFIX)

    def _sibling(self, label: str) -> Path:
        return self._target.with_name(f".{self._target.name}.{label}-{os.getpid()}")

    @property
    def path(self) -> Path:
        """The directory to write into: the staging sibling while the transaction is open, the
        target after it was committed."""
        if self.committed:
            return self.final
        if self._staging is None:
            raise RuntimeError("OutputDirectory.path is only valid inside the `with` block")
        return self._staging

    def __enter__(self) -> OutputDirectory:
        try:
            self._created = make_parents(self._target.parent, self.what, self.final)
            self._lock.acquire()
            self._recover()
            # Checked again under the lock: another writer may have finished meanwhile.
            check_target(self.final, overwrite=self.overwrite, what=self.what, lock_held=True)
            staging = self._sibling("partial")
            try:
                staging.mkdir()
            except OSError as error:
                raise output_error_from(self.what, self.final, "create its staging directory",
                                        error) from None
            self._staging = staging
        except BaseException:
            self._release()
            raise
        return self

    def _recover(self) -> None:
        recover_leftovers(self._target)

    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            with deferred_signals():
                if exc_type is None:
                    self._commit()
                else:
                    self._keep(exc)
        finally:
            self._release()
        return False

    def _commit(self) -> None:
        staging, target = self.path, self._target
        try:
            if target.exists() and any(target.iterdir()):
                if not self.overwrite:  # files appeared without the lock: do not mix
                    raise OutputError(f"{self.what} {self.final} was filled by someone else "
                                      f"meanwhile: use --overwrite to replace it")
                aside = self._sibling("old")
                os.rename(target, aside)
                os.rename(staging, target)
                remove_tree(aside)
            elif target.exists() and _is_cwd_or_ancestor(target):
                # `--out .` (empty): replacing the directory would leave this process and the
                # user's shell in a deleted one, so move the entries in instead (under the lock,
                # into an empty directory: nothing old to mix with).
                for entry in sorted(staging.iterdir()):
                    os.rename(entry, target / entry.name)
                staging.rmdir()
            else:
                # rename(2) replaces an empty directory atomically.
                os.rename(staging, target)
            _fsync_path(target.parent, directory=True)
        except OSError as error:
            failure = output_error_from(self.what, self.final, "move the outputs into place",
                                        error)
            self._keep(failure)
            raise failure from None
        except OutputError as failure:
            self._keep(failure)
            raise
        self.committed = True
        self._staging = None
        # An `.incomplete` of an earlier attempt at the same target is superseded now.
        remove_tree(self.incomplete_path)

    def _keep(self, error: BaseException) -> None:
        staging = self._staging
        if staging is None or not staging.exists():
            return
        self._staging = None
        if not any(staging.iterdir()):
            staging.rmdir()  # nothing computed (e.g. a refusal inside the block): leave nothing
            return
        kept = self.incomplete_path
        if kept.exists():
            old = self._sibling("stale-incomplete")  # not ".old-*": that is _recover's
            os.rename(kept, old)
            remove_tree(old)
        os.rename(staging, kept)
        self.kept = kept
        kept_shown = self.final.parent / kept.name if self.final.name else kept
        reason = ("interrupt" if isinstance(error, (KeyboardInterrupt, SystemExit))
                  else f"error ({type(error).__name__})")
        untouched = (f"{self.final} is unchanged" if self._target.exists()
                     else f"{self.final} was not created")
        self.message = (f"kept what was computed before the {reason} in {kept_shown} "
                        f"({untouched})")
        if self.echo is not None:
            self.echo(self.message)

    def _release(self) -> None:
        # A staging directory still here means keeping it failed: it stays (hidden) for the
        # next writer's _recover rather than losing what it holds without a word.
        self._staging = None
        self._lock.release()
        if not self.committed and self.kept is None:
            remove_empty(self._created)
