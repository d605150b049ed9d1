"""CANopen (CiA 301) and the CiA 402 profile: COB-IDs, PDO mapping, the EDS, the drive's
objects and state machine."""
