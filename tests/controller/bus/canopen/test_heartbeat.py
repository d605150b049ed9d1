"""The 0x1016 heartbeat consumer entry (`controller.bus.canopen.heartbeat`)."""

from __future__ import annotations

import pytest

from controller.bus.canopen.heartbeat import ConsumerEntry


def test_encode_and_parse_are_inverse_with_the_node_in_bits_23_16() -> None:
    e = ConsumerEntry(0x7F, 350)
    assert e.encode() == 0x007F_015E and ConsumerEntry.parse(0x007F_015E) == e and e.used


@pytest.mark.parametrize(("value", "node", "ms"), [
    (0x0000_0000, 0, 0),  # the EDS default: not used
    (0x0005_0000, 5, 0),  # time 0: not used
    (0x0000_0064, 0, 100),  # node-ID 0: not used
    (0x0085_0064, 0x85, 100),  # node-ID above 127: not used (never node 5)
])
def test_entries_without_a_time_or_a_node_id_in_1_127_are_not_used(
        value: int, node: int, ms: int) -> None:
    e = ConsumerEntry.parse(value)
    assert (e.node_id, e.time_ms, e.used) == (node, ms, False)


def test_the_reserved_bits_and_out_of_range_fields_are_refused() -> None:
    with pytest.raises(ValueError, match="reserved"):
        ConsumerEntry.parse(0x0105_0064)
    with pytest.raises(ValueError, match="node-ID"):
        ConsumerEntry(256, 100).encode()
    with pytest.raises(ValueError, match=r"0\.\.65535"):
        ConsumerEntry(5, 0x1_0000).encode()
