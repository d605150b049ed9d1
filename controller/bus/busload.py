"""Classic-CAN bus load of the HIL frame schedule, with worst-case bit stuffing.

Frame length (Davis, Burns, Bril, Lukkien 2007, "CAN schedulability analysis refuted,
revisited and revised"): a data frame with s data bytes is g + 8 s + 13 bits plus at
most floor((g + 8 s - 1) / 4) stuff bits, g = 34 for 11-bit IDs and 54 for 29-bit IDs
(the 13 bits are CRC delimiter, ACK, EOF and the 3-bit interframe space). DLC 8 with
an 11-bit ID: 111 bits, 135 with worst-case stuffing.

The schedule comes from the DBC (`controller.bus.own.schedule`). Run
``python -m controller.bus.busload`` for the figures at 500 kbit/s and 1 Mbit/s.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

from controller.bus.own.schedule import PeriodicFrame, hil_schedule


def frame_bits(dlc: int, *, extended: bool = False, stuffing: bool = True) -> int:
    """Bits of one classic CAN data frame incl. interframe space (worst-case stuffing)."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN DLC must be 0..8, got {dlc}")
    g = 54 if extended else 34
    stuff = (g + 8 * dlc - 1) // 4 if stuffing else 0
    return g + 8 * dlc + 13 + stuff


def periodic_bits(f: PeriodicFrame, stuffing: bool = True) -> int:
    """Bits of one frame of the schedule."""
    return frame_bits(f.dlc, extended=f.extended, stuffing=stuffing)


def cycle_bits(frames: Iterable[PeriodicFrame], cycle: int, *, stuffing: bool = True) -> int:
    """Bits on the bus in control cycle `cycle`."""
    return sum(periodic_bits(f, stuffing) for f in frames if f.due(cycle))


def mean_bits_per_cycle(frames: Iterable[PeriodicFrame], *, stuffing: bool = True) -> float:
    """Average bits per control cycle."""
    return sum(periodic_bits(f, stuffing) / f.period for f in frames)


def peak_bits_per_cycle(frames: Sequence[PeriodicFrame], *, stuffing: bool = True) -> int:
    """Bits in the busiest control cycle of one hyperperiod."""
    hyper = math.lcm(*(f.period for f in frames)) if frames else 1
    return max(cycle_bits(frames, k, stuffing=stuffing) for k in range(hyper))


def bus_load(bits_per_cycle: float, bitrate: float, cycle_hz: float = 1000.0) -> float:
    """Fraction of the bus (or of one cycle) the bits occupy: bits * cycle_hz / bitrate."""
    return bits_per_cycle * cycle_hz / bitrate


def main() -> None:
    frames = hil_schedule()
    print(f"{'frame':<28}{'period':>7}{'phase':>6}{'bits':>6}")
    for f in frames:
        print(f"{f.name:<28}{f.period:>7}{f.phase:>6}{periodic_bits(f):>6}")
    mean, peak = mean_bits_per_cycle(frames), peak_bits_per_cycle(frames)
    nominal = mean_bits_per_cycle(frames, stuffing=False)
    print(f"\nbits per 1 ms cycle: mean {mean:.1f} (no stuffing {nominal:.1f}), peak {peak}")
    for bitrate in (500e3, 1e6):
        print(f"{bitrate / 1e3:>6.0f} kbit/s: load {bus_load(mean, bitrate):6.1%} "
              f"(no stuffing {bus_load(nominal, bitrate):6.1%}), "
              f"busiest cycle {bus_load(peak, bitrate):6.1%} of 1 ms")


if __name__ == "__main__":
    main()
