"""The plant as a CiA 402 drive in cyclic synchronous torque: the device (state machine,
plant cycle), its object dictionary, the CANopen slave services and the node's loop."""
