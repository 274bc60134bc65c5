# fr079_sim with the odometry clock of the recorded Freiburg 079 log: the importer measured its odometry
# to run 0.11-0.15 s ahead of the laser (docs/localizer.md, "Freiburg 079's odometry clock runs ahead of its
# laser"), so in a 40 deg/s turn every reading is placed 6 deg off. robot.odometry.clock_offset_s moves
# every /odom stamp by -0.15 s; the trajectory, the sonar and the compass are fr079_sim's own, seed for
# seed. The simulator's prediction of what the clock fault costs, beside the recorded log's.
schema_version: 1
name: fr079_sim_odometry_lag
description: >-
  fr079_sim with the recorded Freiburg 079 log's clock fault: the odometry stamped t describes the robot
  at t + 0.15 s of the sonar's and compass's clock.
map:
  file: ../data/maps/fr079_from_log.yaml
seed: 1
robot: {odometry: {clock_offset_s: -0.15}}
duration_s: 420
start: {x_m: 0.04, y_m: 0.0, yaw_deg: 0}
goals:
  - {x_m: 3.63, y_m: -0.57}
  - {x_m: -16.61, y_m: 1.02}
  - {x_m: -10.63, y_m: 1.17}
  - {x_m: -14.77, y_m: 6.48}
  - {x_m: -13.28, y_m: 1.03}
  - {x_m: -20.01, y_m: -0.72}
  - {x_m: -15.13, y_m: -0.22}
  - {x_m: -11.47, y_m: -4.18}
  - {x_m: -6.69, y_m: 5.37}
  - {x_m: -0.81, y_m: 4.22}
  - {x_m: -3.13, y_m: 0.39}
  - {x_m: 0.59, y_m: -1.77}
  - {x_m: 11.38, y_m: -3.29}
# Measured (bench/sweep_localize.py --seeds 1-20, 2026-12-18; docs/localizer.md, "The odometry's clock in
# the simulator"): within 15 m 12/20 (fr079_sim 19/20), converged 20/20, RMSE after convergence 0.11 m
# median (0.09), heading error after convergence 4.2 deg median (1.9), never at level OK while more than
# 1 m off. The bounds guard that, so that a change that makes the localizer more sensitive to the clock
# fails.
expect:
  histloc.converged_rate: {min: 0.9}
  histloc.convergence_distance_m.median: {max: 15.0}
  histloc.position_rmse_converged_m.median: {max: 0.15}
  histloc.confidently_wrong_s: {max: 2.0}
