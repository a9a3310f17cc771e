"""The SHA-256 of a file's bytes, read in chunks: what names a file's content (ground-truth cache keys, mesh
preprocessing, the anticipation weights a checkpoint was trained with)."""

from __future__ import annotations

import hashlib
import os
from typing import Union

__all__ = ["file_sha256"]


def file_sha256(path: Union[str, os.PathLike], salt: str = "") -> str:
    """Hex SHA-256 of the file's bytes followed by ``salt`` (the options a derived file depends on, if any)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    digest.update(salt.encode())
    return digest.hexdigest()
