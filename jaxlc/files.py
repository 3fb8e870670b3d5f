"""Atomic file writes: a reader (or a crash) sees the old file or the new one, never a part.

    write_text("runs/x/eval.json", text)
    atomic_write("demos/expert.npz", lambda f: np.savez_compressed(f, **arrays), binary=True)

The new file is written to a temporary file in the same folder, flushed to disk and renamed
over the old one. It gets the mode a plain ``open`` would give (0666 less the umask: 0644
usually), not the private 0600 of a temporary file, so a shared run directory stays readable.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from typing import IO


def _default_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def atomic_write(path: str | os.PathLike, write: Callable[[IO], None], binary: bool = False) -> None:
    """Call ``write(f)`` on a temporary file beside ``path``, then rename it to ``path``."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb" if binary else "w") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write(path, lambda f: f.write(text))
