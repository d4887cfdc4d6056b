"""The formation monitor: potential energy, free-length errors and visualization markers."""
