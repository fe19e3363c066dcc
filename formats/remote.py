"""Paths that a cluster can reach: fsspec URLs (``s3://``, ``gs://``, ``file://``, ``memory://``).

The stages read and write local files (they seek, map and sync). A URL input is copied to a
local scratch folder first (:func:`staged_input`) and never written; a URL output is written
locally and then committed (:func:`committed_output`) so that it appears complete or not at
all:

- on a filesystem with a rename (``file://``, ``memory://``, HDFS, SFTP...): uploaded under a
  temporary name beside the target, then moved onto it;
- on an object store (S3, GCS, Azure), where an object appears only once its upload is
  complete: a file is put straight onto its key; a report folder's files are put first and its
  marker last, and a folder without its marker counts as absent (:func:`is_complete`).

``file://`` URLs are plain local paths and are used as such. fsspec comes with the
``armtrack[cluster]`` extra and is imported only when a URL is given.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import re
import shutil
import tempfile
import uuid
from collections.abc import Iterator

from armtrack.formats.errors import FormatError

#: protocols whose objects appear only when their upload completes, and that have no rename
OBJECT_STORES = frozenset({"s3", "s3a", "gs", "gcs", "az", "abfs", "abfss", "adl", "oss"})
_SCHEME = re.compile(r"^([a-zA-Z][a-zA-Z0-9+.\-]*)://")
#: the URLs the local copies of this context's staged inputs stand for (provenance names the URL)
_STAGED: contextvars.ContextVar[dict[str, str]] = contextvars.ContextVar("armtrack_staged", default={})


def protocol(path: str) -> str | None:
    """The URL's scheme (``s3``, ``memory``...), or None for a local path (``file://`` too)."""
    m = _SCHEME.match(str(path))
    if m is None or m.group(1).lower() == "file":
        return None
    return m.group(1).lower()


def is_url(path) -> bool:
    """Whether ``path`` names something only fsspec reaches."""
    return protocol(os.fspath(path)) is not None if isinstance(path, (str, os.PathLike)) else False


def local_path(path: str) -> str:
    """``file:///a/b`` -> ``/a/b``; other paths as given."""
    path = os.fspath(path)
    return path[len("file://"):] if path.lower().startswith("file://") else path


def display_name(path) -> str:
    """The name a path is recorded under: the URL a staged local copy stands for, else the path."""
    text = os.fspath(path)
    return _STAGED.get().get(text, text)


def filesystem(url: str):
    """The fsspec filesystem of ``url`` and the path within it."""
    try:
        import fsspec
    except ImportError:
        raise FormatError(f"{url}: URLs need fsspec; install the cluster extra: pip install 'armtrack[cluster]'") from None
    try:
        fs, _, paths = fsspec.get_fs_token_paths(url)
    except ImportError as e:  # the protocol's own package (s3fs, gcsfs...) is missing
        raise FormatError(f"{url}: {e}") from None
    except ValueError as e:
        raise FormatError(f"{url}: {e}") from None
    return fs, paths[0]


def join(folder: str, name: str) -> str:
    """``name`` inside ``folder``, a URL or a local path."""
    return f"{folder.rstrip('/')}/{name}" if is_url(folder) else os.path.join(local_path(folder), name)


def exists(path: str) -> bool:
    if not is_url(path):
        return os.path.exists(local_path(path))
    fs, p = filesystem(path)
    return _call(lambda: fs.exists(p), path)


def is_dir(path: str) -> bool:
    if not is_url(path):
        return os.path.isdir(local_path(path))
    fs, p = filesystem(path)
    return _call(lambda: fs.isdir(p), path)


def list_recordings(folder: str) -> list[str]:
    """The ``*.mcap`` files directly in a URL folder, sorted, as URLs."""
    fs, p = filesystem(folder)
    names = _call(lambda: fs.ls(p, detail=False), folder)
    return sorted(join(folder, os.path.basename(str(n).rstrip("/"))) for n in names if str(n).endswith(".mcap"))


def make_folder(path: str) -> None:
    if not is_url(path):
        os.makedirs(local_path(path), exist_ok=True)
        return
    fs, p = filesystem(path)
    if protocol(path) not in OBJECT_STORES:  # an object store has prefixes, not folders
        _call(lambda: fs.makedirs(p, exist_ok=True), path)


def is_complete(path: str, *, mcap: bool = False, marker: str | None = None) -> bool:
    """Whether an output is there and whole: an MCAP file (``mcap``) that ends with its closing
    magic, a folder with its ``marker`` file (written last), or any other file (written whole or
    not at all)."""
    from armtrack.formats.mcap.records import MAGIC

    try:
        if marker is not None:
            return exists(join(path, marker))
        if not exists(path) or is_dir(path):
            return False
        return not mcap or read_tail(path, len(MAGIC)) == MAGIC
    except (OSError, FormatError):
        return False


def read_tail(path: str, n: int) -> bytes:
    """The last ``n`` bytes of a file (fewer if it is shorter)."""
    if not is_url(path):
        with open(local_path(path), "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - n))
            return f.read()
    fs, p = filesystem(path)

    def tail():
        size = fs.size(p)
        with fs.open(p, "rb") as f:
            f.seek(max(0, size - n))
            return f.read()
    return _call(tail, path)


@contextlib.contextmanager
def staged_input(path: str) -> Iterator[str]:
    """A local path holding ``path``'s bytes for the duration of the block: the path itself
    when it is local, else a copy in a scratch folder (removed at the end)."""
    if not is_url(path):
        yield local_path(path)
        return
    with _scratch(path, "armtrack-stage-") as (fs, p, local):
        if not _call(lambda: fs.exists(p), path):
            raise FormatError(f"cannot read {path}: no such file")
        _call(lambda: fs.get(p, local, recursive=_call(lambda: fs.isdir(p), path)), path)
        token = _STAGED.set({**_STAGED.get(), local: path})
        try:
            yield local
        finally:
            _STAGED.reset(token)


@contextlib.contextmanager
def committed_output(path: str, *, folder: bool = False, marker: str | None = None) -> Iterator[str]:
    """A local path to write ``path``'s content at; committed to ``path`` when the block ends
    without an error (nothing appears there otherwise). ``folder``: the content is a folder,
    whose ``marker`` file is committed last."""
    if not is_url(path):
        yield local_path(path)
        return
    with _scratch(path, "armtrack-out-") as (fs, p, local):
        yield local
        if os.path.exists(local):  # else the stage wrote nothing
            _call(lambda: _commit(fs, p, local, folder, marker, protocol(path) in OBJECT_STORES), path)


@contextlib.contextmanager
def _scratch(url: str, prefix: str):
    """(filesystem, path in it, a local path of the same name in a new scratch folder), the
    folder removed at the end."""
    fs, p = filesystem(url)
    scratch = tempfile.mkdtemp(prefix=prefix)
    try:
        yield fs, p, os.path.join(scratch, os.path.basename(p.rstrip("/")) or "data")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _commit(fs, p: str, local: str, folder: bool, marker: str | None, object_store: bool) -> None:
    if object_store:
        if folder:
            if fs.exists(p):
                fs.rm(p, recursive=True)
            names = sorted(os.listdir(local), key=lambda n: n == marker)  # the marker last
            for name in names:
                fs.put_file(os.path.join(local, name), f"{p}/{name}")
        else:
            fs.put_file(local, p)
        return
    tmp = f"{p.rstrip('/')}.tmp-{uuid.uuid4().hex[:12]}"
    try:
        if folder:
            fs.put(local, tmp, recursive=True)
        else:
            fs.put_file(local, tmp)
        if fs.exists(p):
            fs.rm(p, recursive=folder)
        fs.mv(tmp, p, recursive=folder)
    except BaseException:
        with contextlib.suppress(Exception):
            fs.rm(tmp, recursive=True)
        raise


def _call(fn, path: str):
    """``fn()``, with the filesystem's errors as one FormatError that names ``path``."""
    try:
        return fn()
    except FormatError:
        raise
    except FileNotFoundError:
        raise FormatError(f"{path}: no such file or folder") from None
    except PermissionError:
        raise FormatError(f"{path}: permission denied; check the credentials for this store") from None
    except OSError as e:
        raise FormatError(f"{path}: {e.strerror or e}") from None
