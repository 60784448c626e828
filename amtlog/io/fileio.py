"""Output: atomic writes (a temporary file beside the target, then one rename) and JSON text."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from amtlog.errors import OutputError, output_error


def atomic_write(path: str | Path, writer: Callable[[Path], object]) -> None:
    """Call ``writer(tmp_path)`` then move ``tmp_path`` to ``path`` in one rename."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise output_error(target, exc) from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        writer(tmp_path)
        os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, target)
    except OSError as exc:
        tmp_path.unlink(missing_ok=True)
        raise output_error(target, exc) from None
    except Exception as exc:
        tmp_path.unlink(missing_ok=True)
        if is_write_error(exc):
            first = (str(exc).splitlines() or [type(exc).__name__])[0]
            raise OutputError(f"{target}: cannot write: {first}") from None
        raise
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def is_write_error(exc: BaseException) -> bool:
    """A polars (or pyarrow) writer's error: the disk is full (ENOSPC), the file too large
    (EFBIG, a size limit), the quota spent (EDQUOT), the file system failed.  polars wraps
    the OS error in its own ComputeError, which is no OSError."""
    return type(exc).__module__.split(".")[0] in ("polars", "pyarrow")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    atomic_write(path, lambda p: p.write_bytes(data))


def refuse_overwrite_inputs(outputs: list[Path], inputs: list[str]) -> Path | None:
    """The first output that is one of the inputs (by resolved path), if any."""
    ins = {Path(i).resolve() for i in inputs}
    for o in outputs:
        if o.resolve() in ins:
            return o
    return None


def json_text(doc: Any) -> str:
    """``doc`` as indented JSON, but in a list the flat objects (start-ups, checks, ...) one per
    line: as readable, greppable line by line, and written by the C encoder (a 2 h recording's
    560 start-ups: 0.3 s with ``indent=2`` throughout, a tenth of that so).  NaN is refused."""
    return _json(doc, "") + "\n"


def _json(o: Any, pad: str) -> str:
    inner = pad + "  "
    if isinstance(o, dict) and o:
        items = (f"{inner}{_dumps(str(k))}: {_json(v, inner)}" for k, v in o.items())
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(o, list) and o and any(isinstance(x, (dict, list)) for x in o):
        lines = (inner + (_dumps(x) if _flat(x) else _json(x, inner)) for x in o)
        return "[\n" + ",\n".join(lines) + "\n" + pad + "]"
    return _dumps(o)


def _flat(o: Any) -> bool:
    """An object whose values hold no further objects: one line."""
    return isinstance(o, dict) and not any(
        isinstance(v, dict) or (isinstance(v, list) and any(isinstance(x, dict) for x in v))
        for v in o.values()
    )


def _dumps(o: Any) -> str:
    return json.dumps(o, allow_nan=False, separators=(", ", ": "), default=_json_default)


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
