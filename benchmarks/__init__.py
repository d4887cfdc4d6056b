"""The project's benchmarks (scripts/benchmark-*): figures printed, not asserted."""
