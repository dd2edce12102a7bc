"""Logs that lie elsewhere: ``http(s)://`` and fsspec URLs (``s3://``, ``gs://``, ...), read where they lie.

A sweep's workers open their own logs (the client sends paths, not signals): a path on a file system the
workers share, or a URL. The readers need a seekable local file (and its name: the format is told by
the suffix), so :func:`local_copy` streams a URL into a temporary file beside nothing else, named as the
URL's last part, and removes it afterwards; an error the reader raises about that file names the URL.

``http(s)://`` is read with the standard library; every other scheme through fsspec
(``s3://`` needs s3fs installed where the logs are read). A folder (a ulog2csv export) cannot be read from
a URL: there is no listing to trust.

Command-line arguments arrive as :class:`~pathlib.Path`, which folds ``http://host/x`` into
``http:/host/x``; :func:`as_location` gives such a path its URL back.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path, PurePosixPath

from ..exceptions import InputError, McsReplayError

__all__ = ["CHUNK_BYTES", "as_location", "content_key", "is_url", "local_copy", "log_key"]

CHUNK_BYTES = 1 << 20
"""How much of a log is held at once while it is copied or hashed (bytes): memory does not grow with it."""

_URL = re.compile(r"^(?P<scheme>[a-zA-Z][a-zA-Z0-9+.-]+)://\S")
_FOLDED = re.compile(r"^(?P<scheme>[a-zA-Z][a-zA-Z0-9+.-]+):/(?P<rest>[^/]\S*)$")
_SCHEMES = ("http", "https", "s3", "s3a", "gs", "gcs", "az", "abfs", "abfss", "ftp", "sftp", "hdfs",
            "webhdfs")
"""The schemes :func:`as_location` unfolds (``C:/x`` stays a path)."""


def is_url(location: str | Path) -> bool:
    """Whether ``location`` is a URL (``scheme://...``) rather than a local path.

    Parameters
    ----------
    location : str or Path
        A log's location.
    """
    return isinstance(location, str) and _URL.match(location) is not None


def as_location(path: str | Path) -> str | Path:
    """A log argument as a location: a URL stays (or becomes again) a string, anything else a Path.

    Parameters
    ----------
    path : str or Path
        What the command line (or a caller) gave; ``Path("http://h/x")`` reads ``http:/h/x``.

    Returns
    -------
    str or Path
        ``"http://h/x"`` for a URL, the path otherwise.
    """
    text = str(path)
    if _URL.match(text):
        return text
    m = _FOLDED.match(text) if not isinstance(path, str) or "://" not in text else None
    if m is not None and m["scheme"].lower() in _SCHEMES:
        return f"{m['scheme']}://{m['rest']}"
    return Path(path)


def _name(url: str) -> str:
    tail = PurePosixPath(url.split("?", 1)[0].split("#", 1)[0]).name
    return tail or "log"


@contextlib.contextmanager
def _opened(url: str) -> Iterator[object]:
    """A binary file object reading ``url`` from its start (stdlib for http(s), else fsspec)."""
    scheme = url.split("://", 1)[0].lower()
    if scheme in ("http", "https"):
        import urllib.error
        import urllib.request

        try:
            with urllib.request.urlopen(url, timeout=60) as response:
                yield response
        except urllib.error.HTTPError as e:
            raise InputError(f"cannot read the log: HTTP {e.code} {e.reason}", source=url) from None
        except (urllib.error.URLError, OSError) as e:
            reason = getattr(e, "reason", e)
            raise InputError(f"cannot read the log: {reason}", source=url) from None
        return
    try:
        import fsspec
    except ImportError:
        raise InputError(f"reading {scheme}:// logs needs fsspec (pip install fsspec) and its {scheme} "
                         "backend", source=url) from None
    try:
        with fsspec.open(url, "rb") as f:
            yield f
    except ImportError as e:
        raise InputError(f"reading {scheme}:// logs needs fsspec's {scheme} backend ({e})",
                         source=url) from None
    except (OSError, ValueError) as e:
        raise InputError(f"cannot read the log: {type(e).__name__}: {e}", source=url) from None


@contextlib.contextmanager
def local_copy(location: str | Path) -> Iterator[Path]:
    """The log at ``location`` as a local file for the readers; a URL is copied, a path is itself.

    Parameters
    ----------
    location : str or Path
        A path, or a URL (:func:`is_url`).

    Yields
    ------
    Path
        A local file (for a URL a temporary copy, named as the URL's last part, removed on exit).

    Raises
    ------
    InputError
        If the URL cannot be read. An error raised inside about the copy names the URL instead.
    """
    if not is_url(location):
        yield Path(location)
        return
    url = str(location)
    folder = tempfile.mkdtemp(prefix="mcs-replay-log-")
    local = Path(folder) / _name(url)
    try:
        with _opened(url) as src, open(local, "wb") as dst:
            shutil.copyfileobj(src, dst, CHUNK_BYTES)  # type: ignore[misc]
        try:
            yield local
        except McsReplayError as e:
            if e.source is not None and str(local) in e.source:
                e.source = e.source.replace(str(local), url)
            e.message = e.message.replace(str(local), url)
            raise
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def content_key(location: str | Path) -> str:
    """A hex digest of a log's content (SHA-256): equal for the same bytes wherever they lie.

    A folder (a ulog2csv export) hashes the names and contents of its files, in name order. The log is
    read in :data:`CHUNK_BYTES` pieces.

    Parameters
    ----------
    location : str or Path
        A path or a URL.

    Returns
    -------
    str
        64 hex digits.

    Raises
    ------
    InputError
        If the log cannot be read.
    """
    digest = hashlib.sha256()

    def feed(f: object) -> None:
        while chunk := f.read(CHUNK_BYTES):  # type: ignore[attr-defined]
            digest.update(chunk)

    if is_url(location):
        with _opened(str(location)) as f:
            feed(f)
        return digest.hexdigest()
    path = Path(location)
    try:
        if path.is_dir():
            for file in sorted(p for p in path.rglob("*") if p.is_file()):
                rel = file.relative_to(path).as_posix().encode()
                size = os.stat(file).st_size
                digest.update(len(rel).to_bytes(8, "little") + rel + size.to_bytes(8, "little"))
                with open(file, "rb") as f:
                    feed(f)
        else:
            with open(path, "rb") as f:
                feed(f)
    except OSError as e:
        raise InputError(f"cannot read the log: {e.strerror or e}", source=str(path)) from None
    return digest.hexdigest()


_VERSION_FIELDS = ("etag", "checksum", "md5", "crc32c", "version_id", "versionid", "last-modified",
                   "lastmodified", "last_modified", "mtime", "updated", "generation")
"""What of a remote object's metadata says which version of its content it is (with its size)."""


def _remote_version(url: str) -> str | None:
    """The server's word for the version of ``url``'s content (ETag, Last-Modified, ...) and its size; None
    if it says nothing usable."""
    scheme = url.split("://", 1)[0].lower()
    fields: dict[str, str] = {}
    try:
        if scheme in ("http", "https"):
            import urllib.request

            request = urllib.request.Request(url, method="HEAD")  # the scheme is checked
            with urllib.request.urlopen(request, timeout=60) as response:
                fields = {k.lower(): v for k, v in response.headers.items()}
            size = fields.get("content-length")
        else:
            import fsspec

            fs, path = fsspec.core.url_to_fs(url)
            info = fs.info(path)
            fields = {str(k).lower(): str(v) for k, v in info.items()}
            size = fields.get("size")
    except Exception:  # any failure: fall back to the content
        return None
    version = [f"{k}={fields[k]}" for k in _VERSION_FIELDS if fields.get(k)]
    if not version or not size:
        return None
    return f"size={size};" + ";".join(version)


def log_key(location: str | Path) -> str:
    """The key of a log's content for a results dataset: :func:`content_key` of a path; of a URL, a digest
    of the URL and the server's word for its version (ETag or Last-Modified, and the size) when it gives
    one -- so the client does not download a remote fleet to key it -- else of its content.

    Parameters
    ----------
    location : str or Path
        A path or a URL.

    Returns
    -------
    str
        64 hex digits.

    Raises
    ------
    InputError
        If the log cannot be read (a URL whose server says nothing of its version).
    """
    if is_url(location):
        version = _remote_version(str(location))
        if version is not None:
            return hashlib.sha256(f"url\0{location}\0{version}".encode()).hexdigest()
    return content_key(location)
