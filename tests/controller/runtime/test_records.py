"""The records writer (controller.runtime.records): atomic files, exact CSV round trips,
strict JSON with the reason beside every null, typed read-back."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.runtime.records import (
    atomic_write_text,
    from_jsonable,
    json_text,
    read_csv,
    read_float_columns,
    read_json,
    write_csv,
    write_json,
)


@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=50))
def test_csv_floats_round_trip_bit_for_bit(values: list[float]) -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "t.csv"
        write_csv(path, ("a", "b"), [(v, -v) for v in values])
        cols = read_float_columns(path)
    assert [float(x).hex() for x in cols["a"]] == [v.hex() for v in values]
    assert cols["b"] == [-v for v in values]


def test_csv_writes_numpy_scalars_as_plain_numbers(tmp_path: Path) -> None:
    write_csv(tmp_path / "t.csv", ("x", "k"), [(np.float64(0.025), np.int64(3))])
    assert (tmp_path / "t.csv").read_text() == "x,k\n0.025,3\n"
    write_csv(tmp_path / "g.csv", ("x",), [(1 / 3,)], float_format=lambda v: f"{v:.10g}")
    assert (tmp_path / "g.csv").read_text() == "x\n0.3333333333\n"


def test_a_cut_table_is_an_error_naming_the_line(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("a,b\n1,2\n3\n")
    with pytest.raises(ValueError, match="line 3 has 1 fields"):
        read_csv(path)
    path.write_text("a,b\n1,x\n")
    with pytest.raises(ValueError, match="'x' is not a number"):
        read_float_columns(path)


def test_atomic_write_leaves_the_old_file_when_writing_fails(tmp_path: Path) -> None:
    path = tmp_path / "f.txt"
    path.write_text("old")

    with pytest.raises(TypeError):
        atomic_write_text(path, 12345)  # type: ignore[arg-type]
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.txt"]  # no temporary left


@dataclass(frozen=True)
class Inner:
    p50: float
    n: int


@dataclass(frozen=True)
class Outer:
    name: str
    inner: Inner
    items: list[Inner] = field(default_factory=list)
    extra: dict[str, int] = field(default_factory=dict)
    maybe: Inner | None = None


def test_json_is_strict_and_names_why_a_value_is_null(tmp_path: Path) -> None:
    obj = Outer("x", Inner(math.nan, 0), [Inner(math.inf, 1)], {"a": 1})
    text = json_text(obj)
    data = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard {c}"))
    assert data["inner"] == {"p50": None, "p50_null_reason": "NaN (not measured or undefined)",
                             "n": 0}
    assert data["items"][0]["p50"] is None and "infinity" in data["items"][0]["p50_null_reason"]
    assert json_text([math.nan, 1.0], indent=None) == "[null, 1.0]"
    write_json(tmp_path / "o.json", obj)
    back = from_jsonable(Outer, read_json(tmp_path / "o.json"))
    assert back.name == "x" and math.isnan(back.inner.p50) and back.items[0].n == 1
    assert back.extra == {"a": 1} and back.maybe is None


def test_read_json_refuses_nan_tokens(tmp_path: Path) -> None:
    (tmp_path / "bad.json").write_text('{"a": NaN}')
    with pytest.raises(ValueError, match="non-standard JSON token NaN"):
        read_json(tmp_path / "bad.json")


def test_from_jsonable_names_a_type_mismatch() -> None:
    with pytest.raises(ValueError, match="expected str"):
        from_jsonable(Outer, {"name": 3, "inner": {"p50": 1.0, "n": 1}})
    with pytest.raises(ValueError, match="expected an object"):
        from_jsonable(Inner, [1, 2])


def test_no_temporary_files_after_many_writes(tmp_path: Path) -> None:
    for i in range(20):
        write_json(tmp_path / "s.json", {"i": i})
    assert os.listdir(tmp_path) == ["s.json"]
    assert read_json(tmp_path / "s.json") == {"i": 19}


def test_record_stream_writes_at_least_every_second_and_completes_on_close(
        tmp_path: Path) -> None:
    """Rows reach the disk while the run goes on (a kill loses at most the last second);
    the record gets its name only when complete."""
    from controller.runtime.records import RecordStream

    now = [0.0]
    path = tmp_path / "node.csv"
    rec = RecordStream(path, ("tick", "x"), flush_s=1.0, clock=lambda: now[0])
    for k in range(500):
        now[0] = k * 0.004  # 250 Hz
        rec.add((k, k * 0.5))
        rec.pump()
    part = path.with_name("node.csv.part")
    assert not path.exists() and part.exists()
    on_disk = part.read_text().splitlines()  # what a kill -9 now would leave
    assert on_disk[0] == "tick,x"
    assert int(on_disk[-1].split(",")[0]) >= 499 - 250  # within the last second
    assert all(len(line.split(",")) == 2 for line in on_disk)
    rec.close()
    assert not part.exists()
    back = read_float_columns(path)
    assert back["tick"] == [float(k) for k in range(500)]
    assert back["x"] == [k * 0.5 for k in range(500)]


@pytest.mark.parametrize("mask", [0o022, 0o027])
def test_files_get_the_mode_open_would_give_them(tmp_path: Path, mask: int) -> None:
    """summary.json, trace.csv, timing.csv were 0600 (mkstemp's mode), every
    other output 0644; now 0666 less the umask, as open() makes them."""
    old = os.umask(mask)
    try:
        paths = [write_json(tmp_path / "s.json", {"a": 1}),
                 write_csv(tmp_path / "t.csv", ["x"], [[1.0]]),
                 atomic_write_text(tmp_path / "r.txt", "x")]
        with open(tmp_path / "plain.txt", "w"):
            pass
    finally:
        os.umask(old)
    plain = (tmp_path / "plain.txt").stat().st_mode & 0o777
    assert plain == 0o666 & ~mask
    assert [p.stat().st_mode & 0o777 for p in paths] == [plain] * 3
