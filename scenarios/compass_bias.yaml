# The issue's compass case: the compass is biased for a long stretch (a steel-framed wing, a machine hall, a
# magnet on the robot), not only near a few structures as in magnetic_disturbance.yaml. Same office and
# route as paper_office.yaml; from 60 s to 180 s, almost half of the run and most of the route through the
# lab, the conference room and the open-plan office, every compass reading is 30 deg off.
schema_version: 1
name: compass_bias
description: >-
  The paper_office route with the compass reading 30 deg off from 60 s to 180 s; the localizer's
  orientation should stay close to the truth where the compass does not.
map:
  file: ../data/paper_office.world
seed: 12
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
events:
  - {type: compass_bias, time_s: 60.0, duration_s: 120.0, bias_deg: 30.0}
expect:
  histloc.converged: true
  histloc.convergence_distance_m: {max: 15.0}
  histloc.position_rmse_converged_m: {max: 0.15}
  histloc.orientation_rmse_deg: {max: 6.0}
  histloc.confidently_wrong_s: {max: 2.0}
  # the bias must actually hurt the compass baseline, or the scenario tests nothing
  compass.orientation_rmse_deg: {min: 10.0}
