"""The follower node of cfc: holds its place in the formation through springs and dampers."""
