"""Files in and out: reading an input file with a one-line error, and the one atomic write."""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable
from pathlib import Path


def read_input(path: Path, error: Callable[[str], Exception]) -> bytes:
    """The bytes of the input file `path`; if it is missing or cannot be read (a folder, no
    permission), raises `error("PATH: why")`, a one-line message."""
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, not a file") from None
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror})") from None


def atomic_write(path: Path, data: bytes) -> None:
    """Write `data` to `path` atomically: to a new temporary file in the same folder (so the rename
    stays on one file system), flushed and fsynced, then moved over `path` with `os.replace`.

    A reader sees the old file or the new one, never a partial write; on any error the temporary file
    is removed and `path` is untouched. Permissions are 0o666 less the umask, as for `open`.
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
