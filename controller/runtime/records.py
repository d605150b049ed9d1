"""The one writer (and reader) of every record and summary file: CSV tables and strict JSON.

Every file is written to a temporary name beside its target and renamed over it, so a
reader sees the old file or the complete new one, never a partial one. CSV: a header row,
then one row per record, ``\\n`` line ends; floats as ``repr`` (reading them back is
exact) unless a `float_format` is given (the trace's ``%.10g``). JSON: strict (RFC 8259):
a non-finite float becomes ``null``, and the reason is recorded beside it under
``"<key>_null_reason"``; dataclasses are written field by field.
"""

from __future__ import annotations

import csv
import dataclasses
import errno
import io
import json
import math
import os
import tempfile
import types
import typing
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

FloatFormat = Callable[[float], str]


class OutputError(Exception):
    """An output file cannot be written (the message names the option, the file and the
    cause): found before a run starts, exit 2."""


def check_writable(path: str | os.PathLike[str] | None, option: str) -> None:
    """OutputError unless a file can be created beside `path` (what the atomic writers
    and the record stream do), checked by creating and removing one."""
    if path is None:
        return
    target = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".check",
                                   dir=target.parent)
    except OSError as exc:
        raise OutputError(f"{option} {target}: cannot write there: "
                          f"{exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(tmp)


def _umask() -> int:
    """The process' umask: from /proc (Linux), else by setting it and putting it back."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write `text` to `path` through a temporary file in the same folder and a rename."""
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600: as open() would, 0644 here
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def _cell(value: object, float_format: FloatFormat | None) -> object:
    if isinstance(value, float):  # numpy's float64 too: written as the Python float
        return float_format(float(value)) if float_format is not None else repr(float(value))
    if hasattr(value, "item") and callable(value.item):  # other numpy scalars
        return value.item()
    return value


def csv_text(columns: Sequence[str], rows: Iterable[Sequence[object]],
             float_format: FloatFormat | None = None) -> str:
    """The CSV text of a table (header + rows)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_cell(v, float_format) for v in row])
    return buf.getvalue()


def write_csv(path: str | os.PathLike[str], columns: Sequence[str],
              rows: Iterable[Sequence[object]], float_format: FloatFormat | None = None
              ) -> Path:
    """A CSV table with a header row, written atomically."""
    return atomic_write_text(path, csv_text(columns, rows, float_format))


def read_csv(path: str | os.PathLike[str]) -> tuple[list[str], list[list[str]]]:
    """(header, rows as strings) of a CSV table; ValueError on a ragged or empty file."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ValueError(f"{path}: empty table (no header)")
    header, body = rows[0], rows[1:]
    for i, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise ValueError(f"{path}: line {i} has {len(row)} fields, the header "
                             f"{len(header)} (a cut or corrupted file)")
    return header, body


def read_float_columns(path: str | os.PathLike[str]) -> dict[str, list[float]]:
    """Columns of a numeric CSV table as floats (bit-exact for ``repr``-written floats)."""
    header, body = read_csv(path)
    cols: list[list[float]] = [[] for _ in header]
    for i, row in enumerate(body, start=2):
        for j, cell in enumerate(row):
            try:
                cols[j].append(float(cell))
            except ValueError:
                raise ValueError(f"{path}: line {i}, column {header[j]!r}: "
                                 f"{cell!r} is not a number") from None
    return dict(zip(header, cols, strict=True))


# --------------------------------------------------------------------------- JSON


def _null_reason(value: float) -> str:
    return "NaN (not measured or undefined)" if math.isnan(value) else \
        f"{'+' if value > 0 else '-'}infinity (unbounded)"


def jsonable(obj: Any) -> Any:
    """A JSON-ready copy: dataclasses and mappings to dicts, tuples to lists, non-finite
    floats to None with a ``<key>_null_reason`` entry beside them in their dict. An object
with a ``to_json()`` method is written as what that returns."""
    if hasattr(obj, "to_json") and not isinstance(obj, type):
        return jsonable(obj.to_json())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        out: dict[str, Any] = {}
        for key, value in obj.items():
            if isinstance(value, float) and not math.isfinite(value):
                out[str(key)] = None
                out[f"{key}_null_reason"] = _null_reason(value)
            else:
                out[str(key)] = jsonable(value)
        return out
    if isinstance(obj, list | tuple):
        return [None if isinstance(v, float) and not math.isfinite(v) else jsonable(v)
                for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return jsonable(obj.item())
    return obj


def json_text(obj: Any, indent: int | None = 2) -> str:
    """Strict JSON of `obj` (see `jsonable`)."""
    return json.dumps(jsonable(obj), indent=indent, allow_nan=False)


def write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Strict JSON, indented, with a final newline, written atomically."""
    return atomic_write_text(path, json_text(obj) + "\n")


def read_json(path: str | os.PathLike[str]) -> Any:
    """A JSON file, parsed strictly (NaN / Infinity tokens are an error)."""

    def reject(token: str) -> float:
        raise ValueError(f"{path}: non-standard JSON token {token}")

    with open(path) as fh:
        return json.load(fh, parse_constant=reject)


def from_jsonable(tp: Any, data: Any) -> Any:
    """Rebuild a value of type `tp` (dataclass, list / tuple / dict of them, optional,
    scalar) from what `jsonable` wrote: unknown keys (e.g. ``*_null_reason``) are
    ignored, null in a float field is NaN. Raises ValueError on a mismatch."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if data is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 1:
            return from_jsonable(inner[0], data)
        return data
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(data, Mapping):
            raise ValueError(f"{tp.__name__}: expected an object, got {data!r}")
        hints = typing.get_type_hints(tp)
        kwargs = {f.name: from_jsonable(hints[f.name], data[f.name])
                  for f in dataclasses.fields(tp) if f.init and f.name in data}
        try:
            return tp(**kwargs)
        except TypeError as exc:
            raise ValueError(f"{tp.__name__}: {exc}") from None
    if origin in (list, tuple) and isinstance(data, list):
        item = args[0] if args else Any
        values = [from_jsonable(item, v) for v in data]
        return values if origin is list else tuple(values)
    if origin is dict and isinstance(data, Mapping):
        item = args[1] if len(args) == 2 else Any
        return {k: from_jsonable(item, v) for k, v in data.items()}
    if tp is float:
        return math.nan if data is None else float(data)
    if tp is int and isinstance(data, bool):
        raise ValueError(f"expected an int, got {data!r}")
    if tp in (int, str, bool) and not isinstance(data, tp):
        raise ValueError(f"expected {tp.__name__}, got {data!r}")
    return data


# --------------------------------------------------------------------------- streaming


class RecordStream:
    """A per-cycle record written while the run goes on, so an abnormal end loses at most
    the last `flush_s` seconds of it.

    Rows are queued with `add` (a list append: nothing else in a node's time-critical
    path); `pump`, called where the node has slack (after its frame is out), formats the
    queued rows and writes them out once `flush_s` has passed since the last write. The
    file is ``<name>.part`` while it grows and is renamed to its name by `close` (a clean
    end); after a kill the ``.part`` file holds every row up to the last write.

    A write that fails (ENOSPC: the disk full, EIO, ...) never raises into the node: the
    file is cut back to the last complete row, `error` names the errno and the file (the
    node puts it in its summary and exits 1), `on_error` is called once with it, and
    later rows are dropped; `close` still gives the record its name, so what was written
    reads back. (Unbuffered writes: no buffer left to fail again.)
    """

    def __init__(self, path: str | os.PathLike[str], columns: Sequence[str],
                 flush_s: float = 1.0, clock: Callable[[], float] | None = None,
                 on_error: Callable[[str], None] | None = None) -> None:
        import time

        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        self.columns = tuple(columns)
        self.flush_s = flush_s
        self.clock = clock or time.monotonic
        self.on_error = on_error
        self.error: str | None = None
        self.path.unlink(missing_ok=True)
        self._fh = open(self.part, "wb", buffering=0)  # noqa: SIM115 (closed by `close`)
        self._good = 0  # bytes on disk, up to the end of the last complete row
        self._queued: list[Sequence[object]] = []
        self._text: list[str] = []
        self._last = self.clock()
        self.closed = False
        if not self._write(csv_text(self.columns, ())):
            self._fh.close()
            raise OSError(self.error)

    def add(self, row: Sequence[object]) -> None:
        if self.error is None:
            self._queued.append(row)

    def _write(self, text: str) -> bool:
        """All of `text` to the file, or (on an OSError) the file cut back to its last
        complete row (those of `text` that reached the disk before it filled are kept), the
        error recorded; False then."""
        data = text.encode()
        view = memoryview(data)
        done = 0
        try:
            while done < len(data):
                done += self._fh.write(view[done:]) or 0
        except OSError as exc:
            name = errno.errorcode.get(exc.errno or 0, f"errno {exc.errno}")
            self.error = f"{name} ({exc.strerror or exc}) writing {self.part}"
            whole = data.rfind(b"\n", 0, done) + 1  # the rows that reached the file whole
            self._good += whole
            try:
                self._fh.truncate(self._good)
                self._fh.seek(self._good)
            except OSError:
                pass
            if self.on_error is not None:
                self.on_error(self.error)
            return False
        self._good += len(data)
        return True

    def pump(self, limit: int = 8) -> None:
        """Format up to `limit` queued rows; write out if `flush_s` has passed."""
        n = min(limit, len(self._queued))
        if n:
            rows, self._queued = self._queued[:n], self._queued[n:]
            self._text.extend(",".join(_fast_cell(v) for v in row) + "\n" for row in rows)
        if self._text and self.clock() - self._last >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        """Format everything queued and write it to the file now."""
        if self.error is not None:
            self._queued, self._text = [], []
            return
        if self._queued:
            self._text.extend(",".join(_fast_cell(v) for v in row) + "\n"
                              for row in self._queued)
            self._queued = []
        if self._text:
            self._write("".join(self._text))
            self._text = []
        self._last = self.clock()

    def close(self) -> Path:
        """Write the rest and rename ``.part`` to the record's name (a complete record)."""
        if not self.closed:
            self.flush()
            if self.error is None:
                try:
                    os.fsync(self._fh.fileno())
                except OSError as exc:
                    self.error = f"{errno.errorcode.get(exc.errno or 0, exc.errno)} " \
                                 f"({exc.strerror}) syncing {self.part}"
            self._fh.close()
            os.replace(self.part, self.path)
            self.closed = True
        return self.path


def _fast_cell(value: object) -> str:
    """One CSV cell of a numeric record (the rows of the nodes: ints and floats)."""
    if isinstance(value, float):
        return repr(float(value))
    return str(value)
