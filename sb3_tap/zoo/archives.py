"""Run directories as bytes (gzipped tar), to move them between a Ray worker and the driver without a shared filesystem."""

from __future__ import annotations

import io
import os
import shutil
import tarfile
from pathlib import Path


def pack_directory(path: str | Path) -> bytes:
    """The files under ``path`` as a gzipped tar (names relative to ``path``).

    :param path: a directory
    """
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz", compresslevel=1) as archive:
        for child in sorted(Path(path).iterdir()):
            archive.add(child, arcname=child.name)
    return buffer.getvalue()


def unpack_into(data: bytes, path: str | Path) -> None:
    """Extract an archive of :func:`pack_directory` into ``path`` (created if missing).

    :param data: the archive
    :param path: destination directory
    """
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as archive:
        if hasattr(tarfile, "data_filter"):  # Python >= 3.10.12 / 3.11.4: no absolute names, links out, devices
            archive.extractall(path, filter="data")
        else:  # pragma: no cover - older interpreters
            for member in archive.getmembers():
                target = (path / member.name).resolve()
                if not str(target).startswith(str(path.resolve())) or member.issym() or member.islnk():
                    raise ValueError(f"unsafe member {member.name!r} in a run archive")
            archive.extractall(path)


def replace_directory(data: bytes, path: str | Path) -> None:
    """Make ``path`` hold exactly the archive's files: extracted beside it first, then swapped in.

    An interruption leaves either the old directory or the new one at ``path`` (and a hidden leftover beside it).

    :param data: an archive of :func:`pack_directory`
    :param path: the directory to replace (or create)
    """
    path = Path(path)
    incoming = path.parent / f".{path.name}.incoming"
    previous = path.parent / f".{path.name}.previous"
    for leftover in (incoming, previous):
        shutil.rmtree(leftover, ignore_errors=True)
    unpack_into(data, incoming)
    if path.exists():
        os.replace(path, previous)
    os.replace(incoming, path)
    shutil.rmtree(previous, ignore_errors=True)
