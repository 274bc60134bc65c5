# A second real building for the simulator: the Freiburg 079 floor (the map histloc builds from the data
# set's corrected laser log, data/maps/fr079_from_log.yaml). The Pioneer 2DX with its 16 sonars and a
# compass drives a tour through the corridor and several offices, the goals taken from the recorded robot's
# own path, then stands still at the last goal until the end (standing still must cost nothing).
schema_version: 1
name: fr079_sim
description: >-
  Global localization on a second real building map (Freiburg 079), sonar and compass, a tour of the
  corridor and offices with a stop at the end.
map:
  file: ../data/maps/fr079_from_log.yaml
seed: 1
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
# Measured (histloc regress --seeds 10, 2026-12-16): converged within 8.0-8.8 m on every seed, RMSE after
# convergence 0.088 m median, never at level OK while wrong; before the sonar's fit judged its false alarms
# (fit.mode monitor) 0/10 within 15 m, up to 33 s confidently wrong.
expect:
  histloc.convergence_distance_m: {max: 15.0}
  histloc.position_rmse_converged_m: {max: 0.15}
  histloc.confidently_wrong_s: {max: 2.0}
