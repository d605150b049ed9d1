"""The plant as a drive on a CAN bus: one module (or package) per drive profile."""
