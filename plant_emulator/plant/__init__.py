"""The unit mass with LuGre-type friction (thesis eq. 2.1-2.4) and its integrators: no CAN,
no controller."""
