# Every obstacle of a run, published once on /obstacles (latched: transient local).

# frame_id: the frame the centres are in (map). Stamp: when they were published.
std_msgs/Header header

# The obstacles; an obstacle's index here is the one cfc_msgs/ObstacleForce names.
Obstacle[] obstacles
