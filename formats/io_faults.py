"""I/O faults of a user's machine, named plainly: a full disk is not a bug.

:func:`io_fault` turns an :class:`OSError` into an :class:`IoFaultError` whose message names the
file, what went wrong in words a user knows, and what to do. Every stage raises these for the
files it reads and writes; the command line prints them as one ``Error:`` line (exit 1). A
broken pipe on stdout is not an error at all: the command line exits quietly, as unix tools do.
"""

from __future__ import annotations

import errno
import os

from armtrack.formats.errors import FormatError

#: errno -> (what happened, what to do); {path} is the file, {doing} "writing" or "reading", {verb} "write"
#: or "read"
_ADVICE: dict[int, tuple[str, str]] = {
    errno.ENOSPC: ("no space left on the device holding {path}",
                   "free some space, or write to another disk with -o"),
    errno.EDQUOT: ("the disk quota is used up where {path} is",
                   "free some of your files, or write to another disk with -o"),
    errno.EFBIG: ("{path} would be larger than the file system or the file-size limit (ulimit -f) allows",
                  "write to another file system, or raise the limit"),
    errno.EACCES: ("permission denied {doing} {path}",
                   "check its permissions and its folder's (ls -ld), or use another path"),
    errno.EPERM: ("the operating system does not allow {doing} {path}",
                  "check its permissions and its folder's (ls -ld), or use another path"),
    errno.EROFS: ("{path} is on a read-only file system",
                  "write to another folder with -o (is the card's lock switch on, or was it mounted read-only?)"),
    errno.EIO: ("an input/output error while {doing} {path}: the disk or card is failing or was removed",
                "check the medium (dmesg), and copy what is on it to a safe disk"),
    errno.ENAMETOOLONG: ("the name {path} is too long for the file system",
                         "choose a shorter file name or folder"),
    errno.EMFILE: ("too many open files while {doing} {path}",
                   "raise the limit (ulimit -n 4096) or run fewer jobs at once (--jobs)"),
    errno.ENFILE: ("the system has too many open files while {doing} {path}",
                   "close other programs, or run fewer jobs at once (--jobs)"),
    errno.ENOENT: ("cannot {verb} {path}: it or its folder does not exist", "check the path"),
    errno.ENOTDIR: ("cannot {verb} {path}: a part of the path is not a folder", "check the path"),
    errno.EISDIR: ("cannot {verb} {path}: it is a folder", "give a file name"),
    errno.ENXIO: ("the device behind {path} is not there", "check that it is plugged in"),
    errno.ENODEV: ("the device behind {path} is not there", "check that it is plugged in"),
}

#: faults of the medium: what was on it before may be gone too, so the salvage of a capture stops trying
MEDIUM_GONE = frozenset({errno.EIO, errno.ENXIO, errno.ENODEV})


class IoFaultError(FormatError):
    """A read or write that the operating system refused: full disk, no permission, a failing medium."""

    def __init__(self, message: str, errno_: int | None, path: str | None):
        super().__init__(message)
        self.errno = errno_
        self.path = path


def describe(e: OSError, path=None, writing: bool = True) -> tuple[str, str]:
    """(what happened, what to do) for ``e`` on ``path`` (``e.filename`` if not given)."""
    shown = _shown(path if path is not None else e.filename)
    doing, verb = ("writing", "write") if writing else ("reading", "read")
    if e.errno in _ADVICE:
        what, todo = _ADVICE[e.errno]
        return what.format(path=shown, doing=doing, verb=verb), todo
    reason = e.strerror or str(e) or type(e).__name__
    return f"cannot {verb} {shown}: {reason}", "check the path and the disk"


def io_fault(e: OSError, path=None, writing: bool = True) -> IoFaultError:
    """The :class:`IoFaultError` for ``e``: one sentence, the path, and what to do."""
    what, todo = describe(e, path, writing)
    return IoFaultError(f"{what}; {todo}", e.errno, _shown(path if path is not None else e.filename))


def is_broken_pipe(e: BaseException) -> bool:
    return isinstance(e, BrokenPipeError) or (isinstance(e, OSError) and e.errno == errno.EPIPE)


def _shown(path) -> str:
    if path is None:
        return "the file"
    if isinstance(path, int):
        return f"file descriptor {path}"
    return "stdout" if os.fspath(path) == "-" else os.fspath(path)
