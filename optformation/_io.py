"""Output files: atomic writes and the output manifest ``outputs.json``.

Two promises of the command line rest on this module:

*Nothing is lost.*  Every file is written to a temporary name beside its
target (``.optformation-tmp-<name>-XXXX<suffix>``), flushed, ``fsync``-ed and
renamed onto the target with :func:`os.replace`, which is atomic on POSIX
and Windows: a reader (or a run interrupted by Ctrl-C, a full disk or a
killed process) sees either the previous complete file or the new complete
file, never half of one.  A failed write removes its temporary file.

*Nothing is mixed.*  A command that writes into a directory opens an
:class:`OutputDir`.  It refuses a directory that holds the files of another
run unless ``force``; with ``force`` it first removes exactly the files that
the earlier run's manifest lists (never anything else).  While the command
runs, every file written through this module inside the directory is
recorded, and the manifest ``outputs.json`` is rewritten after each one, so
that even an interrupted run leaves a manifest naming what it wrote.  When
the command ends, files that reached the directory by other means (e.g.
``matplotlib``'s ``savefig``) are found by comparing the directory with a
snapshot taken before the run, and recorded too.  :attr:`OutputDir.files` is
what this run wrote: the list printed under ``outputs:``.

The manifest::

    {
      "format": 1,
      "written_by": "optformation 0.1.0",
      "version": "0.1.0",
      "command": "run",
      "argv": ["run", "ch2-example1", "--out", "out"],
      "problem": "ch2-example1",
      "problem_sha256": "5f0c...",      # of the effective problem file (problem.toml)
      "started": "2025-01-01T12:00:00+00:00",
      "finished": "2025-01-01T12:00:05+00:00",   # null while running
      "complete": true,                  # false: interrupted or failed
      "files": ["problem.toml", "result.json", "trajectory.npz", ...]
    }
"""

from __future__ import annotations

import contextlib
import contextvars
import datetime as _dt
import errno
import hashlib
import json
import os
import secrets
import sys
from pathlib import Path
from typing import Any, Iterator

from .errors import ValidationError

__all__ = [
    "MANIFEST",
    "TMP_PREFIX",
    "atomic_path",
    "atomic_open",
    "write_text",
    "write_bytes",
    "write_json",
    "savez",
    "sha256_text",
    "OutputDir",
    "check_output_dir",
    "read_limited",
]

#: name of the manifest file in every output directory
MANIFEST = "outputs.json"
#: prefix of the temporary files of :func:`atomic_path`
TMP_PREFIX = ".optformation-tmp-"
#: the manifest format
MANIFEST_FORMAT = 1
#: above this many entries, the directory snapshot gives up (only recorded files are known)
_SNAPSHOT_LIMIT = 20_000

_CURRENT: contextvars.ContextVar["OutputDir | None"] = contextvars.ContextVar("optformation_output_dir", default=None)


# ---------------------------------------------------------------------------
# atomic writes
# ---------------------------------------------------------------------------

def _fsync_dir(directory: Path) -> None:
    """``fsync`` a directory so that a rename in it is durable (best effort: not on every OS)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _temp_beside(path: Path) -> tuple[int, Path]:
    """Create a new temporary file beside ``path`` (mode 0o666 less the umask, like an ordinary file)."""
    for _ in range(100):
        tmp = path.parent / f"{TMP_PREFIX}{path.stem}-{secrets.token_hex(4)}{path.suffix}"
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(path))  # pragma: no cover


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success make it ``path`` atomically.

    The caller writes the temporary file by name (useful for writers that
    take a file name, such as ``matplotlib``'s ``savefig``, which reads the
    format from the suffix: the temporary name keeps ``path``'s suffix).  On
    leaving the block without an exception the file is ``fsync``-ed and
    renamed onto ``path`` (:func:`os.replace`) and recorded in the active
    :class:`OutputDir`; on an exception it is removed and the exception
    propagates.  The parent directory must exist.

    Only a regular file is ever replaced: a symbolic link is followed (the
    file it points to is replaced, the link stays), and an existing target
    that is not a regular file (``/dev/null``, ``/dev/stdout``, a FIFO) is
    written through directly -- a rename onto a device would replace the
    device itself.
    """
    path = Path(path)
    if path.exists() and not path.is_file():  # (both follow symbolic links)
        if path.is_dir():
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
        yield path  # a device or a FIFO: no temporary name, no rename
        return
    if path.is_symlink():
        if not path.exists():
            yield path  # a dangling link: writing through it creates its target
            return
        path = path.resolve()  # a link to a regular file: replace that file, keep the link
    fd, tmp = _temp_beside(path)
    os.close(fd)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)
    _record(path)


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", *, encoding: str | None = "utf-8", newline: str | None = None):
    """Open a temporary file beside ``path`` for writing; rename it onto ``path`` when the block succeeds.

    ``mode`` is ``"w"`` (text, ``encoding``) or ``"wb"``.  See :func:`atomic_path`.
    """
    if mode not in ("w", "wb"):
        raise ValidationError("mode", mode, "must be 'w' or 'wb'")
    with atomic_path(path) as tmp:
        if mode == "wb":
            fh = open(tmp, "wb")
        else:
            fh = open(tmp, "w", encoding=encoding, newline=newline)
        with fh:
            yield fh
        # atomic_path fsyncs the temporary file before the rename


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; return the path."""
    with atomic_open(path, "w") as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; return the path."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as indented JSON (numpy values converted, non-finite floats as ``null``) atomically."""
    from ._json import jsonable

    return write_text(path, json.dumps(jsonable(obj), indent=2, allow_nan=False) + "\n")


def savez(path: str | Path, *, compressed: bool = True, **arrays) -> Path:
    """``numpy.savez_compressed`` (or ``savez``) to ``path`` atomically; return the path."""
    import numpy as np

    with atomic_open(path, "wb") as fh:
        (np.savez_compressed if compressed else np.savez)(fh, **arrays)
    return Path(path)


def sha256_text(text: str) -> str:
    """The SHA-256 of ``text`` (UTF-8), hex."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def read_limited(path: str | Path, limit: int) -> bytes | None:
    """Read at most ``limit`` bytes of ``path``; ``None`` if it holds more (never reads more than ``limit + 1``).

    Works for regular files, pipes and devices alike (``/dev/zero`` is
    refused after ``limit + 1`` bytes instead of filling the memory).
    """
    with open(path, "rb") as fh:
        data = fh.read(limit + 1)
    return None if len(data) > limit else data


@contextlib.contextmanager
def writing_results(summary: dict | None):
    """Turn an ``OSError`` of the block into :class:`~optformation.errors.OutputError` carrying ``summary``.

    The drivers write ``result.json`` and the trajectory inside it, so that a
    full disk ends in one line naming the file while the caller still knows
    the run's outcome (its exit status).
    """
    from .errors import OutputError

    try:
        yield
    except OutputError:
        raise
    except OSError as exc:
        raise OutputError(exc.filename if exc.filename is not None else "an output file",
                          exc.strerror or str(exc) or type(exc).__name__, summary) from None


def figures_or_warn(make, *args, what: str = "figures", stream=None, **kwargs) -> list:
    """``make(*args, **kwargs)`` (a function that writes figures and returns their paths), or ``[]`` and a warning.

    A figure that cannot be drawn or written (a full disk, a missing
    font, a plotting bug) is reported on standard error as one
    ``warning:`` line and never costs the results written before it.
    """
    try:
        return list(make(*args, **kwargs) or [])
    except Exception as exc:  # noqa: BLE001 - any failure of a figure is a warning, by design
        text = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        print(f"warning: {what} not (all) written: {text}", file=stream or sys.stderr)
        return []


# ---------------------------------------------------------------------------
# output directories
# ---------------------------------------------------------------------------

def _record(path: Path) -> None:
    od = _CURRENT.get()
    if od is not None:
        od.record(path)


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _version() -> str:
    from ._version import __version__

    return __version__


def check_output_dir(path: str | Path, *, option: str = "--out") -> Path:
    """Check that ``path`` can be an output directory (it need not exist); return it.

    Raises
    ------
    ValidationError
        Naming ``option`` and the path: it is a file or a device
        (``/dev/null``), one of its parents is not a directory, or it is not
        writable.
    """
    p = Path(path)
    text = str(path)
    if text == "":
        raise ValidationError(option, text, "must name a directory")
    if p.exists() or p.is_symlink():
        if not p.is_dir():
            what = "a file" if p.is_file() else ("a broken symbolic link" if not p.exists() else "not a directory (a device or a socket)")
            raise ValidationError(option, text, f"is {what}; give a directory")
        if not os.access(p, os.W_OK | os.X_OK):
            raise ValidationError(option, text, "is a directory that is not writable")
        return p
    # the first existing ancestor must be a writable directory
    for parent in p.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValidationError(option, text, f"cannot be created: {parent} is not a directory")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise ValidationError(option, text, f"cannot be created: {parent} is not writable")
            break
    return p


def _listed_files(root: Path) -> dict[str, tuple]:
    """``{relative path: (inode, mtime_ns, size)}`` of the regular files under ``root`` (temp files and the manifest excluded)."""
    out: dict[str, tuple] = {}
    stack = [root]
    count = 0
    while stack:
        d = stack.pop()
        try:
            entries = list(os.scandir(d))
        except OSError:
            continue
        for e in entries:
            count += 1
            if count > _SNAPSHOT_LIMIT:
                return out
            try:
                if e.is_dir(follow_symlinks=False):
                    stack.append(Path(e.path))
                    continue
                st = e.stat(follow_symlinks=False)
            except OSError:
                continue
            rel = Path(e.path).relative_to(root).as_posix()
            if rel == MANIFEST or e.name.startswith(TMP_PREFIX):
                continue
            out[rel] = (st.st_ino, st.st_mtime_ns, st.st_size)
    return out


def _safe_entry(root: Path, rel: Any) -> Path | None:
    """The path of manifest entry ``rel`` if it is a plain relative path inside ``root``."""
    if not isinstance(rel, str) or not rel or os.path.isabs(rel) or "\\" in rel:
        return None
    parts = Path(rel).parts
    if any(p in ("..", "") for p in parts):
        return None
    p = root / rel
    try:
        if os.path.commonpath([os.path.realpath(p.parent), os.path.realpath(root)]) != os.path.realpath(root):
            return None
    except ValueError:
        return None
    return p


class OutputDir:
    """An output directory of one command: refuses mixing, records what is written, keeps the manifest.

    Parameters
    ----------
    path : str or Path
        The directory (created by :meth:`prepare`).
    command : str
        The command (``"run"``, ``"demo"``, ...), written to the manifest.
    problem : str, optional
        The problem's name.
    problem_sha256 : str, optional
        The hash of the effective problem (:func:`sha256_text` of its TOML).
    argv : list of str, optional
        The command line (default ``sys.argv[1:]``).
    option : str
        The option that named the directory, for messages (``"--out"``).

    Use::

        out = OutputDir(path, command="run", problem=name, problem_sha256=h)
        out.prepare(force=args.force)   # checks, cleans with force, creates
        with out:                       # records writes, keeps outputs.json
            write_json(out.path / "result.json", summary)
        out.files                       # what this run wrote
    """

    def __init__(self, path: str | Path, *, command: str, problem: str | None = None,
                 problem_sha256: str | None = None, argv: list[str] | None = None, option: str = "--out"):
        if isinstance(path, str) and path.strip() == "":
            raise ValidationError(option, path, "must name a directory")
        self.path = Path(path)
        self.command = str(command)
        self.problem = problem
        self.problem_sha256 = problem_sha256
        self.argv = list(sys.argv[1:] if argv is None else argv)
        self.option = option
        self._files: list[str] = []
        self._before: dict[str, tuple] = {}
        self._token = None
        self._started = None
        self._finished = None
        self._complete = False
        self.removed: list[Path] = []
        self.kept_foreign: int = 0
        self._created = False
        self._discarded = False

    # -- preparing ---------------------------------------------------------------
    def prepare(self, *, force: bool = False, allow_existing: bool = False) -> "OutputDir":
        """Check the directory, clean an earlier run's files with ``force``, create it, write the manifest.

        Parameters
        ----------
        force : bool
            Replace an earlier run: remove the files its ``outputs.json``
            lists (only those), then write.  A directory without a manifest
            that is not empty is written into, and its files are kept.
        allow_existing : bool
            Accept an earlier run's files and keep them (``sweep --resume``).

        Raises
        ------
        ValidationError
            (field ``--out``) for a path that cannot be a directory, or a
            non-empty directory without ``force``.
        """
        p = check_output_dir(self.path, option=self.option)
        if p.is_dir():
            manifest = p / MANIFEST
            others = _listed_files(p)
            has_manifest = manifest.is_file()
            try:
                non_empty = any(True for _ in os.scandir(p))
            except OSError as exc:
                raise ValidationError(self.option, str(self.path), f"cannot be read ({exc.strerror})") from None
            if non_empty and not allow_existing:
                if has_manifest:
                    old = self._read_manifest(manifest)
                    desc = self._describe(old)
                    if not force:
                        raise ValidationError(
                            self.option, str(self.path),
                            f"holds the outputs of an earlier run ({desc}); give --force to replace them, "
                            "or choose another directory")
                    self._remove_listed(old)
                elif others or non_empty:
                    if not force:
                        raise ValidationError(
                            self.option, str(self.path),
                            "is not empty and was not written by optformation (it has no outputs.json); "
                            "choose an empty or new directory, or give --force to write into it (its files are kept)")
                    self.kept_foreign = len(others)
        self._created = not p.exists()
        try:
            p.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ValidationError(self.option, str(self.path), f"cannot be created ({exc.strerror})") from None
        self._before = _listed_files(p)
        self._started = _now()
        self._write_manifest()
        return self

    def _read_manifest(self, manifest: Path) -> dict:
        try:
            data = json.loads(manifest.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            return {"files": None}
        return data if isinstance(data, dict) else {"files": None}

    @staticmethod
    def _describe(old: dict) -> str:
        files = old.get("files")
        what = f"optformation {old.get('command', '?')}"
        if old.get("problem"):
            what += f" of {old['problem']}"
        if isinstance(files, list):
            what += f", {len(files)} file{'s' if len(files) != 1 else ''} listed in {MANIFEST}"
        else:
            what += f", {MANIFEST} unreadable"
        if old.get("complete") is False:
            what += ", incomplete"
        return what

    def _remove_listed(self, old: dict) -> None:
        root = self.path
        files = old.get("files")
        if not isinstance(files, list):
            raise ValidationError(self.option, str(root),
                                  f"{MANIFEST} is unreadable, so the files of the earlier run are not known; "
                                  "remove them yourself or choose another directory")
        parents: set[Path] = set()
        for rel in files:
            p = _safe_entry(root, rel)
            if p is None:
                continue  # never follow an entry out of the directory
            try:
                if p.is_symlink() or p.is_file():
                    p.unlink()
                    self.removed.append(p)
                    parents.add(p.parent)
            except OSError as exc:
                raise ValidationError(self.option, str(root), f"cannot remove {p} of the earlier run ({exc.strerror})") from None
        # temporary files of an interrupted write, beside the listed files
        for d in parents | {root}:
            with contextlib.suppress(OSError):
                for e in os.scandir(d):
                    if e.name.startswith(TMP_PREFIX) and e.is_file(follow_symlinks=False):
                        os.unlink(e.path)
        # sub-directories left empty
        for d in sorted(parents, key=lambda q: len(q.parts), reverse=True):
            while d != root and root in d.parents:
                try:
                    d.rmdir()
                except OSError:
                    break
                d = d.parent
        with contextlib.suppress(FileNotFoundError):
            (root / MANIFEST).unlink()

    # -- recording ---------------------------------------------------------------
    def record(self, path: str | Path) -> None:
        """Record ``path`` as written by this run (ignored outside the directory); rewrite the manifest."""
        p = Path(path)
        try:
            rel = p.absolute().relative_to(self.path.absolute()).as_posix()
        except ValueError:
            return
        if rel == MANIFEST or rel in self._files:
            return
        self._files.append(rel)
        with contextlib.suppress(OSError):  # kept in memory; finish() tries again
            self._write_manifest()

    def _write_manifest(self) -> None:
        data = {
            "format": MANIFEST_FORMAT,
            "written_by": f"optformation {_version()}",
            "version": _version(),
            "command": self.command,
            "argv": self.argv,
            "problem": self.problem,
            "problem_sha256": self.problem_sha256,
            "started": self._started,
            "finished": self._finished,
            "complete": self._complete,
            "files": list(self._files),
        }
        target = self.path / MANIFEST
        fd, tmp = _temp_beside(target)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(json.dumps(data, indent=2) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, target)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise

    def _sweep_new_files(self) -> None:
        after = _listed_files(self.path)
        for rel, sig in sorted(after.items()):
            if self._before.get(rel) != sig and rel not in self._files:
                self._files.append(rel)

    def finish(self, complete: bool = True) -> None:
        """Add the files that appeared by other means, mark the manifest finished (``complete``)."""
        self._sweep_new_files()
        self._finished = _now()
        self._complete = bool(complete)
        with contextlib.suppress(OSError):  # a full disk must not hide the run's own error
            self._write_manifest()

    def discard(self) -> None:
        """Remove what this run wrote, the manifest, and the directory if :meth:`prepare` created it and it is empty.

        For a run refused by a late check (a :class:`ValidationError` of the
        solver, after ``problem.toml`` was written): the directory is left as
        it was found, so that the corrected command needs no ``--force``.
        """
        self._sweep_new_files()
        for p in self.files:
            with contextlib.suppress(OSError):
                p.unlink()
        self._files = []
        self._discarded = True
        with contextlib.suppress(OSError):
            (self.path / MANIFEST).unlink()
        if self._created:
            with contextlib.suppress(OSError):
                self.path.rmdir()

    def __enter__(self) -> "OutputDir":
        if self._started is None:
            raise ValidationError("OutputDir", str(self.path), "call prepare() before entering")
        self._token = _CURRENT.set(self)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        _CURRENT.reset(self._token)
        self._token = None
        if not self._discarded:
            self.finish(complete=exc_type is None)

    @property
    def files(self) -> list[Path]:
        """The files this run wrote (in the order written; the manifest itself excluded)."""
        return [self.path / rel for rel in self._files]
