"""Writing result files atomically: a reader (or a resumed run) sees the old file or the new one, never half of one."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def atomic_path(path: str | Path) -> Iterator[str]:
    """A temporary file beside ``path`` to write to; it replaces ``path`` when the block ends without an error.

    The temporary name keeps ``path``'s extension (``np.savez`` would otherwise append ``.npz``); on an error (or an
    interruption) it is removed and ``path`` is left as it was.

    :param path: the destination
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=path.stem + ".", suffix=".partial" + path.suffix)
    os.close(handle)
    try:
        yield temporary
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.remove(temporary)


def write_text_atomically(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through :func:`atomic_path`.

    :param path: the destination
    :param text: the whole content
    """
    with atomic_path(path) as temporary, open(temporary, "w", newline="") as handle:
        handle.write(text)


def write_json_atomically(path: str | Path, data: Any) -> None:
    """Write ``data`` as indented JSON to ``path`` through :func:`atomic_path`.

    :param path: the destination
    :param data: JSON-serialisable data
    """
    write_text_atomically(path, json.dumps(data, indent=2))
