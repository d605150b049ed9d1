"""This project's own frames: the DBC, the codec, CRC, counters, the send schedule and the
receiver's checks."""
