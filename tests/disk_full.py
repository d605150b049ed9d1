"""A disk that fills up. `FullDisk`: the record writer's real file object swapped for one
on the same file that refuses, with a real ENOSPC, any byte beyond `limit` (what a full
disk does to a write), so the writer under test is the real one, with its real error path.
`small_disk`: a real filesystem that fills up (a tmpfs of a few pages; root)."""

from __future__ import annotations

import contextlib
import errno
import io
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path


class FullDisk(io.FileIO):
    """A FileIO on `path` (appending) whose writes stop at `limit` bytes of file."""

    def __init__(self, path: str | os.PathLike[str], limit: int) -> None:
        super().__init__(path, "r+b")
        self.seek(0, os.SEEK_END)
        self.limit = limit

    def write(self, data) -> int:  # type: ignore[no-untyped-def, override]
        room = self.limit - self.tell()
        if room <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return super().write(memoryview(data)[:room])


def fill_up(stream, limit: int) -> None:  # type: ignore[no-untyped-def]
    """Make the disk under a RecordStream full at `limit` bytes of its file."""
    stream._fh.close()
    stream._fh = FullDisk(stream.part, limit)


@contextlib.contextmanager
def small_disk(where: str | os.PathLike[str], size: str = "64k") -> Iterator[Path]:
    """A real filesystem of `size` (tmpfs) mounted at `where` for the block, unmounted
    after: a disk that fills up. Skips the test if it cannot be mounted (needs root)."""
    import pytest

    path = Path(where)
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    got = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size},mode=0755", "tmpfs",
                          str(path)], capture_output=True, text=True)
    if got.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {got.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)
