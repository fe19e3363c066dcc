"""Atomic output: a file appears under its name only once it is complete.

Every command writes through :func:`atomic_output`. A file is written beside its target under
a hidden temporary name and renamed on success; ``-`` (stdout) is spooled to a temporary
file and copied out only on success, so a failed stage never feeds half a file downstream.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import BinaryIO, Iterator

from armtrack.formats.errors import FormatError
from armtrack.formats.io_faults import io_fault, is_broken_pipe

STDIO = "-"


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """Yield a binary stream that becomes ``path`` (or stdout for ``-``) on success.

    An :class:`OSError` of the output (a full disk, no permission, a failing medium) leaves
    nothing behind and becomes an :class:`~armtrack.formats.io_faults.IoFaultError` naming
    ``path``; a broken pipe on stdout is passed on as it is (the command line exits quietly).
    """
    if str(path) == STDIO:
        yield from _spooled_stdout()
        return
    target = Path(path)
    directory = target.parent if str(target.parent) else Path(".")
    if target.is_dir():
        raise FormatError(f"cannot write {target}: it is a directory; give a file name")
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=directory)
    except FileNotFoundError:
        raise FormatError(f"cannot write {target}: folder {directory} does not exist") from None
    except OSError as e:
        raise io_fault(e, target) from None
    try:
        with os.fdopen(fd, "wb") as f, SyncBehind(f.fileno()) as behind:
            yield f
            f.flush()
            behind.stop()
            os.fsync(f.fileno())
            os.fchmod(f.fileno(), 0o666 & ~_umask())  # mkstemp makes 0600; be an ordinary file
        os.replace(tmp_name, target)
    except BaseException as e:
        with contextlib.suppress(OSError):
            os.unlink(tmp_name)
        if isinstance(e, OSError):
            raise _output_fault(e, target, tmp_name) from None
        raise


class SyncBehind:
    """Hands a growing file's pages to the disk as it is written, from another thread, so that
    the closing fsync waits for the last ``STEP`` bytes rather than the whole file (the kernel
    would hold gigabytes dirty before writing any: its background threshold is a share of RAM).

    A write-back error seen here is raised by :meth:`stop` (the kernel reports it only once).
    """

    #: bytes written between two hand-overs
    STEP = 64 << 20
    #: how often the file's size is looked at, s
    POLL_S = 0.05

    def __init__(self, fd: int):
        import threading

        self.fd = fd
        self.error: OSError | None = None
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, name="armtrack-sync-behind", daemon=True)

    def __enter__(self) -> "SyncBehind":
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.done.set()
        self.thread.join()

    def _run(self) -> None:
        synced = 0
        while not self.done.wait(self.POLL_S):
            try:
                size = os.fstat(self.fd).st_size
                if size - synced >= self.STEP:
                    os.fdatasync(self.fd)
                    synced = size
            except OSError as e:
                self.error = e
                return

    def stop(self) -> None:
        """Stop handing over; raise what the hand-overs met."""
        self.done.set()
        self.thread.join()
        if self.error is not None:
            raise self.error


def _spooled_stdout() -> Iterator[BinaryIO]:
    spool = f"the spool of stdout in {tempfile.gettempdir()}"
    try:
        tmp = tempfile.TemporaryFile()
    except OSError as e:
        raise io_fault(e, spool) from None
    with tmp:
        try:
            yield tmp
            tmp.seek(0)
        except OSError as e:
            raise _output_fault(e, spool, None) from None
        out = sys.stdout.buffer
        try:
            shutil.copyfileobj(tmp, out, 1 << 20)
            out.flush()
        except OSError as e:
            if is_broken_pipe(e):
                raise
            raise io_fault(e, STDIO) from None


def _output_fault(e: OSError, target, tmp_name) -> BaseException:
    """The error to raise for ``e`` while writing ``target``: ours, unless it was about another file."""
    if is_broken_pipe(e):
        return e
    if e.filename is not None and e.filename != tmp_name:
        return io_fault(e, e.filename, writing=False)  # a file the stage opened itself, e.g. an input
    return io_fault(e, target)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
