"""The leader node of cfc: follows the path generated from waypoints."""
