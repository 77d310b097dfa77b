# Yamaha YK250X joint speed limits for iiir. Kwon et al. give the robot's speed as
# an integer percentage (1-100) of its 4000 mm/s maximum, and its repeatability as
# +/-0.01 mm. The arm joints' limits are set so that each alone moves the quill at 4000 mm/s
# at full reach (4000 / 250 mm = 16 rad/s, 4000 / 150 mm = 26.7 rad/s); the Z and R limits,
# 1.1 m/s and 1020 deg/s, are the catalogue's. The acceleration limits are iiir's assumption
# (full speed in 0.05 s, about 2 g at the quill), not published values.
source: Kwon et al. and Yamaha YK-X series catalogue (YK250X); accelerations assumed
max_velocity: [16.0, 26.67, 1.1, 17.8]      # rad/s, rad/s, m/s, rad/s
max_acceleration: [320.0, 533.4, 22.0, 356.0]
max_speed_mm_s: 4000.0
repeatability_mm: 0.01
