"""Path generation from waypoints and the leader vehicle that tracks the path."""
