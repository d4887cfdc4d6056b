"""The step laws of cfc, free of ROS: vehicle, path, formation, forces, control, node cores."""
