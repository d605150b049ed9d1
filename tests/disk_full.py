"""A disk that fills up: the record writer's real file object swapped for one on the same
file that refuses, with a real ENOSPC, any byte beyond `limit` (what a full disk does to
a write), so the writer under test is the real one, with its real error path."""

from __future__ import annotations

import errno
import io
import os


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
