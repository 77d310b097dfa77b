# UR5 joint speed limits as in its description (rad/s); no acceleration
# limits are published there, so none are checked (null).
source: the UR5 description of pytorch-kinematics' tests (after Universal Robots)
max_velocity_rad_s: [3.15, 3.15, 3.15, 3.2, 3.2, 3.2]
max_acceleration_rad_s2: null
