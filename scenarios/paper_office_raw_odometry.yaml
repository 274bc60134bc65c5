# The paper's experiment (paper_office.yaml) with raw, uncalibrated odometry. The other scenarios' robot
# runs a calibration close to its actual wheel errors (the paper compares with calibrated odometry); a real
# log's raw odometry is not calibrated: the Intel lab's heading drifts 1-3 deg per metre against its
# corrected poses. The localizer must learn that drift (orientation.drift_*) to keep its heading.
schema_version: 1
name: paper_office_raw_odometry
description: >-
  The paper_office route with the raw odometry of an uncalibrated robot: its wheels' diameters differ
  by 1 % and its wheelbase is 3 % wider than the nominal one the odometry assumes, so the odometry
  heading drifts about 1.7 deg per metre driven and counts 3 % more turning than the robot turns, the
  order of the raw odometry of the recorded Intel and Freiburg 079 logs (docs/localizer.md, "Odometry
  drift").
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
noise:
  odometry:
    actual: {ed: 1.01, eb: 1.03}
    calibration: {ed: 1.0, eb: 1.0}   # the nominal wheels: nothing calibrated
expect:
  # What the learnt odometry drift reaches (seeds 7-16: converged 9/10, held lock within 1.4 m in every
  # seed, RMSE after convergence 0.11-0.15 m, never at level OK while more than 1 m off); without it
  # (orientation.drift_travel_m: null) no seed converges. The paper_office goals (within 15 m in >= 98 %)
  # are not met here: three seeds lose the track once and converge only after 42 m.
  histloc.converged_rate: {min: 0.8}
  histloc.held_lock_distance_m: {max: 5.0}
  histloc.position_rmse_converged_m.max: {max: 0.2}
  histloc.confidently_wrong_s: {max: 2.0}
