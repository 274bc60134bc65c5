# The paper's experiment (ERK 2005, sec. 5): a Pioneer 2DX in an 18 m x 55 m office floor, global
# localization from an unknown start, a route through the corridors and rooms with several orientation
# changes from the gradient navigation. The localizer is never told `start`.
schema_version: 1
name: paper_office
description: >-
  Global localization in the paper's 18 x 55 m office: start in the entrance hall, up the west corridor
  past ten identical offices (into one of them) to the lab, round the L-shaped corner into the conference
  room, through the open-plan office, down the east corridor with visits to the meeting room and an
  office, and back to the hall. About 120 m at up to 0.5 m/s; the robot reaches the last goal at about
  255 s (measured, seed 7).
map:
  file: ../data/paper_office.world
seed: 7
duration_s: 280
start: {x_m: 2.5, y_m: 6.0, yaw_deg: 0}
robot: {max_speed_mps: 0.5}
goals:
  - {x_m: 6.0, y_m: 9.0}      # hall, at the mouth of the west corridor
  - {x_m: 6.0, y_m: 28.75}    # west corridor, in front of an office door (the ambiguous stretch)
  - {x_m: 3.0, y_m: 29.8}     # inside that office
  - {x_m: 6.0, y_m: 28.75}    # back out
  - {x_m: 6.0, y_m: 45.0}     # at the lab door
  - {x_m: 4.0, y_m: 45.0}     # inside the lab, beside the island
  - {x_m: 6.0, y_m: 49.0}     # the L-shaped corner
  - {x_m: 5.8, y_m: 52.5}     # into the conference room, past its table
  - {x_m: 9.5, y_m: 49.0}     # east leg of the L, at the open-plan door
  - {x_m: 10.8, y_m: 46.3}    # open plan, between the desk islands
  - {x_m: 12.0, y_m: 41.0}    # at the double door to the east corridor
  - {x_m: 12.0, y_m: 30.2}    # east corridor, at the meeting-room door
  - {x_m: 15.5, y_m: 30.3}    # inside the meeting room, past the table
  - {x_m: 12.0, y_m: 30.2}    # back out
  - {x_m: 12.0, y_m: 19.75}   # at an east office door
  - {x_m: 15.0, y_m: 20.3}    # inside that office
  - {x_m: 12.0, y_m: 11.0}    # south end of the east corridor
  - {x_m: 14.5, y_m: 5.2}     # back in the hall, in front of the lift
# both localizers on every case: the paper's method and the Monte Carlo baseline (AMCL's filter)
methods: [histloc, mcl]
expect:
  histloc.converged: true
  histloc.convergence_distance_m: {max: 15.0}
  # DESIGN.md accuracy goals: converge in >= 98 % of runs within 15 m, RMSE after convergence <= 0.15 m
  histloc.converged_rate: {min: 0.98}
  histloc.position_rmse_converged_m: {max: 0.15}
  histloc.orientation_rmse_deg: {max: 5.0}
  mcl.converged_rate: {min: 0.9}
  # the paper's method at least as reliable as the baseline (20 seeds measured: 1.0 both)
  histloc.success_rate >= mcl.success_rate: true
