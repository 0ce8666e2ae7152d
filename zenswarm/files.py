"""Files in and out: reading an input file with a one-line error, and the one atomic write."""

from __future__ import annotations

import os
import secrets
import stat
from collections.abc import Callable
from pathlib import Path

MAX_INPUT_BYTES = 16 * 1024 * 1024
"""The largest input file (scenario, parameters, sweep) read: 16 MB, far beyond any real one."""


def read_input(path: Path, error: Callable[[str], Exception]) -> bytes:
    """The bytes of the input file `path`, valid UTF-8 text; else raises `error("PATH: why")`, a
    one-line message: missing, a folder, not a regular file (a FIFO, device or socket: checked with
    `stat` before anything is opened, so a FIFO never blocks), larger than `MAX_INPUT_BYTES`, not
    readable (no permission) or not text (undecodable bytes, NUL)."""
    try:
        info = path.stat()
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except NotADirectoryError:
        raise error(f"{path}: no such file (a parent is not a folder)") from None
    except (OSError, ValueError) as exc:  # ValueError: an embedded NUL in the path
        raise error(f"{path}: cannot read ({getattr(exc, 'strerror', None) or exc})") from None
    if stat.S_ISDIR(info.st_mode):
        raise error(f"{path}: is a folder, not a file")
    if not stat.S_ISREG(info.st_mode):
        raise error(f"{path}: not a regular file (a FIFO, device or socket)")
    if info.st_size > MAX_INPUT_BYTES:
        raise error(f"{path}: too large ({info.st_size} bytes; at most {MAX_INPUT_BYTES})")
    try:
        # O_NONBLOCK: should a FIFO replace the file after the stat, opening it does not wait
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror})") from None
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise error(f"{path}: not a regular file (a FIFO, device or socket)")
        try:
            data = fh.read(MAX_INPUT_BYTES + 1)
        except OSError as exc:
            raise error(f"{path}: cannot read ({exc.strerror})") from None
    if len(data) > MAX_INPUT_BYTES:
        raise error(f"{path}: too large (more than {MAX_INPUT_BYTES} bytes)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not a text file (invalid UTF-8 at byte {exc.start})") from None
    if "\0" in text:
        raise error(f"{path}: not a text file (a NUL byte at {text.index(chr(0))})")
    return data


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
