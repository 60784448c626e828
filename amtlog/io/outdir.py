"""A results folder (``estimate --out DIR``) replaced as a whole, never left half written.

Each file of a results folder was atomic, but a run killed after its first file left the new
``observations.parquet`` beside the previous run's other files, and ``report`` read the mix.
:class:`ResultsFolder` builds the new folder in a hidden sibling (``.DIR.amtlog-new-*``) and
puts it in place with one exchange of the two names (``renameat2(RENAME_EXCHANGE)`` on Linux;
elsewhere two renames, and a run killed between them is repaired by the next one).  At any
moment ``DIR`` is the old folder or the new one, whole.

- Files in the old folder that amtlog does not write (a report, plots, notes) are carried into
  the new one (hard links where possible), so replacing the folder loses nothing.
- Two runs into one ``DIR`` do not race: the second fails at once (exit 9) while the first
  holds the lock ``.DIR.amtlog-lock`` beside it (an flock, released when the process ends,
  however it ends; the empty lock file stays).
- Leftovers of killed runs (``.DIR.amtlog-new-*``, ``.DIR.amtlog-old-*``, and
  ``.amtlog-parts-*`` inside ``DIR``) are removed by the next run into ``DIR``.
- Nothing is created before :meth:`ResultsFolder.commit`: a run that fails (a missing input)
  leaves no folder behind.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import os
import shutil
import uuid
from pathlib import Path
from types import TracebackType
from typing import IO

from amtlog.errors import OutputError, output_error

_RENAME_EXCHANGE = 2  # linux/fs.h
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap the names ``a`` and ``b`` in one step; False where the system cannot."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    rc = fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False  # no such call, or a file system without exchange
    raise OSError(err, os.strerror(err), str(b))


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


class ResultsFolder:
    """``with ResultsFolder(out) as rf:`` write into ``rf.path``, then ``rf.commit()``.

    Leaving the block without :meth:`commit` (an error, Ctrl-C) removes the new folder and
    leaves ``out`` as it was.

    Parameters
    ----------
    target
        The results folder to replace (or create).
    owned
        Names of the files amtlog writes there: the other entries of an existing folder are
        carried into the new one.
    """

    def __init__(self, target: Path, owned: tuple[str, ...]) -> None:
        self.target = Path(os.path.abspath(target))
        self.owned = set(owned)
        self.path = self.target.parent / f".{self.target.name}.amtlog-new-{uuid.uuid4().hex[:8]}"
        self._lock: IO[bytes] | None = None
        self._done = False

    def _sibling(self, kind: str) -> Path:
        return self.target.parent / f".{self.target.name}.amtlog-{kind}"

    def __enter__(self) -> ResultsFolder:
        t = self.target
        if t.exists() and not t.is_dir():
            raise OutputError(f"{t}: cannot write: not a folder")
        with contextlib.suppress(OSError):
            cwd = Path.cwd().resolve()
            if t.resolve() in (cwd, *cwd.parents):  # the current folder is in the target
                raise OutputError(
                    f"{t}: cannot write: a results folder is replaced whole, and this one holds"
                    " the current folder; give a folder under it"
                )
        try:
            t.parent.mkdir(parents=True, exist_ok=True)
            self._take_lock()
            self._clean()
            self.path.mkdir()
        except OSError as exc:
            self._release()
            raise output_error(t, exc) from None
        return self

    def _take_lock(self) -> None:
        import fcntl

        lock = self._sibling("lock").open("a+b")
        try:
            fcntl.flock(lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.seek(0)
            who = lock.read().decode(errors="replace").strip() or "?"
            lock.close()
            raise OutputError(
                f"{self.target}: another amtlog run (pid {who}) is writing this results folder;"
                " wait for it or choose another --out"
            ) from None
        lock.seek(0)
        lock.truncate()
        lock.write(str(os.getpid()).encode())
        lock.flush()
        self._lock = lock

    def _release(self) -> None:
        if self._lock is not None:
            with contextlib.suppress(OSError):
                self._lock.seek(0)
                self._lock.truncate()
            self._lock.close()  # closing the file releases the flock
            self._lock = None

    def _clean(self) -> None:
        """Undo what killed runs left: a missing folder is put back, temporaries removed."""
        t = self.target
        olds = sorted(t.parent.glob(f".{t.name}.amtlog-old-*"), key=lambda p: p.stat().st_mtime)
        if not t.exists() and olds:
            # killed between the two renames of the fallback: the old folder is whole
            os.rename(olds[-1], t)
            olds = olds[:-1]
        for p in (*olds, *t.parent.glob(f".{t.name}.amtlog-new-*")):
            shutil.rmtree(p, ignore_errors=True)
        if t.is_dir():
            for p in t.glob(".amtlog-parts-*"):
                shutil.rmtree(p, ignore_errors=True)

    def commit(self) -> None:
        """Put the new folder in place of the old one (which is then removed)."""
        t = self.target
        try:
            if t.is_dir():
                self._carry_over()
            _fsync_tree(self.path)
            if not t.exists():
                os.rename(self.path, t)
            elif _exchange(self.path, t):
                shutil.rmtree(self.path, ignore_errors=True)  # the old folder, now here
            else:
                old = self._sibling(f"old-{uuid.uuid4().hex[:8]}")
                os.rename(t, old)
                os.rename(self.path, t)
                shutil.rmtree(old, ignore_errors=True)
            _fsync(t.parent)
        except OSError as exc:
            raise output_error(t, exc) from None
        self._done = True

    def _carry_over(self) -> None:
        for entry in os.scandir(self.target):
            if entry.name in self.owned or entry.name.startswith(".amtlog-"):
                continue
            dst = self.path / entry.name
            if dst.exists():
                continue
            if entry.is_dir(follow_symlinks=False):
                shutil.copytree(entry.path, dst, symlinks=True, copy_function=_link_or_copy)
            elif entry.is_symlink():
                os.symlink(os.readlink(entry.path), dst)
            else:
                _link_or_copy(entry.path, str(dst))

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if not self._done:
            shutil.rmtree(self.path, ignore_errors=True)
        self._release()


def _fsync(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _fsync_tree(path: Path) -> None:
    """The folder's files and entries on disk before its name moves (a crash must not leave
    a folder whose files have no data)."""
    for p in path.iterdir():
        if p.is_file():
            _fsync(p)
    _fsync(path)
