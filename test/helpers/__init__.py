"""Helpers shared by the cfc test suite."""
