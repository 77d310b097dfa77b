# ABB IRB 2400 joint speed and acceleration limits, as published by
# ROS-Industrial's abb_irb2400_support (joint_limits.yaml, Apache-2.0).
# The acceleration limits there (1.0 rad/s^2) are the package's planning
# defaults, not the arm's mechanical capability; iiir reports against them
# but keeps them apart from the speed limits, which are the arm's.
source: ROS-Industrial abb_irb2400_support, joint_limits.yaml
max_velocity_rad_s: [2.618, 2.618, 2.618, 6.2832, 6.2832, 7.854]
max_acceleration_rad_s2: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
