"""A disk that fills up or fails, for fault-injection tests.

:class:`FaultyDisk` wraps every file opened for writing under a folder (through ``open``,
``io.open`` and ``os.fdopen``, which is how armtrack opens every file it writes). The folder has
``free`` bytes; a write that does not fit writes what fits and then raises, as a real file
system does. Truncating a file gives its bytes back. Modes:

- ``enospc``: the write that does not fit raises ENOSPC (or ``errno``, e.g. EDQUOT); later writes
  that fit again (after a truncate) succeed;
- ``eio``: from the write that does not fit on, every write, flush, truncate and fsync raises EIO
  (the medium went away);
- ``eacces`` / ``erofs`` / ``emfile`` / ``enametoolong``: opening a file for writing there fails at once.

In a subprocess: set ``ARMTRACK_FAULTY_DISK=mode:free:folder`` and run
``python -c "import faulty_disk; faulty_disk.install_from_env(); ..."`` with this folder on the
path (:func:`armtrack_command`).
"""

from __future__ import annotations

import builtins
import errno
import io
import os
import sys

OPEN_ERRORS = {"eacces": errno.EACCES, "erofs": errno.EROFS, "emfile": errno.EMFILE,
               "enametoolong": errno.ENAMETOOLONG}
HERE = os.path.dirname(os.path.abspath(__file__))


class FaultyDisk:
    def __init__(self, folder, free: int = 0, mode: str = "enospc", errno_: int = errno.ENOSPC):
        self.folder = os.path.realpath(str(folder))
        self.free = int(free)
        self.mode = mode
        self.errno = errno.EIO if mode == "eio" else errno_
        self.tripped = False  # the first write that did not fit has happened
        self.faults = 0
        self._saved = None

    # --- the file system ---------------------------------------------------------------------

    def covers(self, path) -> bool:
        if isinstance(path, int):
            try:
                path = os.readlink(f"/proc/self/fd/{path}")
            except OSError:
                return False
        try:
            real = os.path.realpath(os.fspath(path))
        except TypeError:
            return False
        return real == self.folder or real.startswith(self.folder + os.sep)

    def fail(self, what: str = ""):
        self.faults += 1
        raise OSError(self.errno, os.strerror(self.errno))

    def take(self, n: int) -> int:
        """How many of ``n`` bytes fit."""
        if self.mode == "eio" and self.tripped:
            return 0
        fits = min(n, self.free)
        self.free -= fits
        if fits < n:
            self.tripped = True
        return fits

    # --- installing ----------------------------------------------------------------------------

    def install(self) -> "FaultyDisk":
        real_open, real_fdopen, real_fsync = builtins.open, os.fdopen, os.fsync
        self._saved = (real_open, io.open, real_fdopen, real_fsync)
        disk = self

        real_os_open, real_mkdir = os.open, os.mkdir
        self._saved += (real_os_open, real_mkdir)

        def refuse(path):
            code = OPEN_ERRORS[disk.mode]
            disk.faults += 1
            raise OSError(code, os.strerror(code), str(path))

        def wrap(f, target, mode):
            writing = any(c in str(mode) for c in "wax+")
            if not writing or not disk.covers(target):
                return f
            return FaultyFile(f, disk)

        def faulty_os_open(path, flags, *args, **kwargs):  # tempfile.mkstemp's way in
            if disk.mode in OPEN_ERRORS and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT) and disk.covers(path):
                refuse(path)
            return real_os_open(path, flags, *args, **kwargs)

        def faulty_mkdir(path, *args, **kwargs):  # tempfile.mkdtemp's
            if disk.mode in OPEN_ERRORS and disk.covers(os.path.dirname(os.path.abspath(path))):
                refuse(path)
            return real_mkdir(path, *args, **kwargs)

        def faulty_open(file, mode="r", *args, **kwargs):
            if disk.mode in OPEN_ERRORS and any(c in str(mode) for c in "wax+") and disk.covers(file):
                refuse(file)
            return wrap(real_open(file, mode, *args, **kwargs), file, mode)

        def faulty_fdopen(fd, mode="r", *args, **kwargs):
            return wrap(real_fdopen(fd, mode, *args, **kwargs), fd, mode)

        def faulty_fsync(fd):
            if disk.mode == "eio" and disk.tripped and disk.covers(fd if isinstance(fd, int) else fd.fileno()):
                disk.fail()
            return real_fsync(fd)

        builtins.open = io.open = faulty_open
        os.fdopen, os.fsync, os.open, os.mkdir = faulty_fdopen, faulty_fsync, faulty_os_open, faulty_mkdir
        return self

    def uninstall(self) -> None:
        if self._saved:
            builtins.open, io.open, os.fdopen, os.fsync, os.open, os.mkdir = self._saved
            self._saved = None

    def __enter__(self):
        return self.install()

    def __exit__(self, *exc):
        self.uninstall()


class FaultyFile:
    """A file on a :class:`FaultyDisk`: writes count against its free space."""

    def __init__(self, f, disk: FaultyDisk):
        self._f = f
        self._disk = disk

    def write(self, b):
        view = memoryview(b).cast("B")
        fits = self._disk.take(view.nbytes)
        if fits < view.nbytes:
            if fits:
                self._f.write(view[:fits])
                self._f.flush()
            self._disk.fail()
        return self._f.write(view)

    def flush(self):
        if self._disk.mode == "eio" and self._disk.tripped:
            self._disk.fail()
        return self._f.flush()

    def truncate(self, size=None):
        if self._disk.mode == "eio" and self._disk.tripped:
            self._disk.fail()
        self._f.flush()
        before = os.fstat(self._f.fileno()).st_size
        result = self._f.truncate(size)
        self._disk.free += max(0, before - os.fstat(self._f.fileno()).st_size)
        return result

    def close(self):
        try:
            self._f.close()
        except OSError:
            pass
        if self._disk.mode == "eio" and self._disk.tripped:
            self._disk.fail()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __iter__(self):
        return iter(self._f)

    def __getattr__(self, name):
        return getattr(self._f, name)


def install_from_env() -> FaultyDisk | None:
    spec = os.environ.get("ARMTRACK_FAULTY_DISK")
    if not spec:
        return None
    mode, free, folder = spec.split(":", 2)
    return FaultyDisk(folder, int(free), mode).install()


def armtrack_command(*args: str) -> list[str]:
    """``armtrack ARGS`` in a fresh interpreter with the faulty disk of the environment installed."""
    code = ("import sys; sys.path.insert(0, %r); import faulty_disk; faulty_disk.install_from_env(); "
            "from armtrack.cli.main import main; sys.argv = ['armtrack'] + sys.argv[1:]; main()") % HERE
    return [sys.executable, "-c", code, *args]
