# ROS map_server map of a 1 m x 0.8 m box with a 0.2 m pillar
image: small.pgm
resolution: 0.1
origin: [-0.5, -0.4, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
