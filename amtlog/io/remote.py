"""Recordings given as fsspec URLs (``s3://bucket/night/rec.mcap``, ``memory://...``,
``file:///...``): read through a local copy, named by their URL everywhere.

fsspec is optional (``pip install 'amtlog[fsspec]'``, plus the protocol's own package, such as
s3fs); a URL without it is a one-line error saying so.  A ``file://`` URL is read in place.
"""

from __future__ import annotations

import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from amtlog.errors import BadInput, InputNotFound

_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
COPY_CHUNK = 8 << 20


def is_url(path: str) -> bool:
    """``path`` is a URL (``proto://...``), not a local path."""
    return bool(_URL.match(path))


def _fs(url: str) -> tuple[Any, str]:
    try:
        import fsspec
    except ImportError:
        raise BadInput(
            f"{url}: a URL input needs fsspec: pip install 'amtlog[fsspec]'"
            " (and the protocol's package, e.g. s3fs for s3://)"
        ) from None
    try:
        return fsspec.core.url_to_fs(url)  # type: ignore[no-any-return]
    except (ImportError, ValueError) as exc:
        raise BadInput(f"{url}: cannot open this URL: {exc}") from None


def expand_url(url: str) -> list[str]:
    """The URL itself, or the URLs its glob (``*``, ``?``, ``[``) matches, sorted."""
    if not any(c in url.split("://", 1)[1] for c in "*?["):
        return [url]
    fs, path = _fs(url)
    found = sorted(fs.glob(path))
    if not found:
        raise InputNotFound(f"{url}: no file matches")
    return [fs.unstrip_protocol(p) for p in found]


@contextmanager
def local_copy(url: str) -> Iterator[str]:
    """A local file with ``url``'s bytes (its own suffix), removed after; a local-filesystem
    URL is its own path."""
    from fsspec.implementations.local import LocalFileSystem

    fs, path = _fs(url)
    if isinstance(fs, LocalFileSystem):
        if not Path(path).exists():
            raise InputNotFound(f"{url}: no such file")
        yield path
        return
    try:
        src = fs.open(path, "rb")
    except FileNotFoundError:
        raise InputNotFound(f"{url}: no such file") from None
    except OSError as exc:
        raise BadInput(f"{url}: cannot read: {exc}") from None
    with tempfile.TemporaryDirectory(prefix="amtlog-url-") as tmp:
        local = Path(tmp) / Path(path).name
        with src, local.open("wb") as dst:
            shutil.copyfileobj(src, dst, COPY_CHUNK)
        yield str(local)


def renamed(exc: BaseException, local: str, url: str) -> BaseException:
    """``exc`` with the local copy's name in its message replaced by the URL."""
    msg = getattr(exc, "message", None)
    if isinstance(msg, str) and local in msg:
        exc.message = msg.replace(local, url)  # type: ignore[attr-defined]
        exc.args = (exc.message, *exc.args[1:])  # type: ignore[attr-defined]
    return exc
