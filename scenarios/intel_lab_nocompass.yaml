# intel_lab without a compass: the real Intel Research Lab map (GMapping-corrected, D. Haehnel), the same
# lap of its ring corridor, but robot.compass is null (no /compass/heading, no compass_link) and /odom starts
# in a random frame of its own per seed: the heading must come from the sonar alone.
schema_version: 1
name: intel_lab_nocompass
description: >-
  Global localization on a real laser-built map: one lap round the Intel lab's ring corridor
  (counter-clockwise seen from above: north, east, south, west), with a detour into the north-west room.
  No compass; the odometry frame is a random rigid offset from the map frame.
map:
  file: ../data/maps/intel_lab_gfs.yaml
seed: 1
duration_s: 240
start: {x_m: -6.5, y_m: -7.3, yaw_deg: 90}
robot: {compass: null}
goals:
  - {x_m: -5.85, y_m: -1.0}   # north-west corner of the ring
  - {x_m: -7.9, y_m: 2.7}     # into the north-west room
  - {x_m: -1.0, y_m: -0.05}   # north corridor
  - {x_m: 5.5, y_m: 0.7}
  - {x_m: 10.15, y_m: -2.0}   # north-east corner
  - {x_m: 12.6, y_m: -6.0}    # east corridor
  - {x_m: 12.95, y_m: -11.0}
  - {x_m: 12.9, y_m: -18.45}  # south-east corner
  - {x_m: 6.0, y_m: -19.0}    # south corridor
  - {x_m: -4.5, y_m: -18.0}   # south-west corner
  - {x_m: -5.85, y_m: -13.0}  # west corridor
  - {x_m: -6.5, y_m: -7.3}    # back at the start
expect:
  # the issue states no separate goals for this map without a compass: intel_lab's bounds
  histloc.converged: true
  histloc.position_rmse_converged_m: {max: 0.4}
