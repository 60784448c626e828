"""Files written together into a folder: all of them, or none (a figure folder, say).

They are written into a temporary sibling folder first; then a missing folder is that
folder renamed, and an existing one gets each file by one rename, with Ctrl-C held
(:func:`amtlog.interrupt.deferred`).  An error or Ctrl-C before that leaves nothing.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path

from amtlog.errors import output_error
from amtlog.interrupt import deferred
from amtlog.io.fileio import _umask


def write_together(folder: str | Path, files: Mapping[str, bytes]) -> list[Path]:
    """Write ``files`` (name -> content) into ``folder``, all or none; returns their paths."""
    d = Path(folder)
    try:
        d.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{d.name}.", suffix=".partial", dir=d.parent))
    except OSError as exc:
        raise output_error(d, exc) from None
    try:
        try:
            for name, data in files.items():
                (tmp / name).write_bytes(data)
            os.chmod(tmp, 0o777 & ~_umask())
            with deferred():
                if not d.exists():
                    os.replace(tmp, d)
                else:
                    for name in files:
                        os.replace(tmp / name, d / name)
        except OSError as exc:
            raise output_error(d, exc) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return [d / name for name in files]
