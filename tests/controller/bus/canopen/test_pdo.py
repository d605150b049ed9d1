"""Precompiled PDO codecs, and the project's EDS and CST mapping."""

from __future__ import annotations

import configparser

import pytest

from controller.bus.canopen import eds
from controller.bus.canopen.pdo import MappingEntry, PdoCodec, PdoError


def test_codec_round_trip_and_length_check() -> None:
    c = PdoCodec("TPDO1", [MappingEntry(0x6041, 0, 16), MappingEntry(0x6064, 0, 32)],
                 [0x0006, 0x0004])
    data = c.encode(0x1237, -123456)
    assert len(data) == c.length == 6 and c.decode(data) == (0x1237, -123456)
    with pytest.raises(PdoError, match="5 bytes"):
        c.decode(data[:5])
    assert MappingEntry.from_raw(0x60640020) == MappingEntry(0x6064, 0, 32)
    assert MappingEntry(0x6071, 0, 16).raw == 0x60710010


def test_codec_refuses_what_it_cannot_map() -> None:
    with pytest.raises(ValueError, match="whole objects"):
        PdoCodec("x", [MappingEntry(0x6041, 0, 8)], [0x0006])
    with pytest.raises(ValueError, match="64"):
        PdoCodec("x", [MappingEntry(0x6064, 0, 32)] * 3, [0x0004] * 3)
    with pytest.raises(ValueError, match="data type"):
        PdoCodec("x", [MappingEntry(0x1008, 0, 8)], [0x0009])


def test_the_eds_parses_and_its_default_pdos_are_the_cst_mapping() -> None:
    od = eds.load_od(node_id=7)
    for layout in eds.CST_PDOS:
        n = eds.default_value(od, layout.map_index, 0)
        got = tuple(MappingEntry.from_raw(eds.default_value(od, layout.map_index, i))
                    for i in range(1, n + 1))
        assert got == layout.entries
        cob_id = eds.default_value(od, layout.com_index, 1)
        base = {"RPDO": 0x200, "TPDO": 0x180}[layout.kind] + 0x100 * (layout.number - 1)
        assert cob_id == base + 7 and eds.default_value(od, layout.com_index, 2) == 1
        assert eds.codec(od, layout).length == sum(e.bits for e in layout.entries) // 8
    assert eds.default_value(od, 0x6502) & (1 << 9)  # CST supported
    assert eds.default_value(od, 0x1000) == 0x00020192


def test_the_eds_is_consistent_ini() -> None:
    ini = configparser.RawConfigParser(inline_comment_prefixes=(";",))
    ini.optionxform = str  # type: ignore[assignment,method-assign]
    ini.read(eds.eds_path())
    listed = []
    for section in ("MandatoryObjects", "OptionalObjects", "ManufacturerObjects"):
        n = int(ini.get(section, "SupportedObjects"))
        listed += [int(ini.get(section, str(i)), 0) for i in range(1, n + 1)]
    objects = sorted(int(s, 16) for s in ini.sections() if len(s) == 4)
    assert sorted(listed) == objects and len(set(listed)) == len(listed)
    for index in objects:
        sec = f"{index:04X}"
        for key in ("ParameterName", "ObjectType"):
            assert ini.has_option(sec, key), (sec, key)
        if ini.has_option(sec, "SubNumber"):
            subs = [s for s in ini.sections() if s.startswith(sec + "sub")]
            assert len(subs) == int(ini.get(sec, "SubNumber")), sec
            for s in subs:
                for key in ("ParameterName", "DataType", "AccessType", "DefaultValue"):
                    assert ini.has_option(s, key), (s, key)
        else:
            for key in ("DataType", "AccessType", "DefaultValue"):
                assert ini.has_option(sec, key), (sec, key)
