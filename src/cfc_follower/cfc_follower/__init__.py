"""The formation model, its spring and damper forces, and the follower controller."""
