"""A recorded run read without ROS: metrics, settling, claims, figures and the report."""
