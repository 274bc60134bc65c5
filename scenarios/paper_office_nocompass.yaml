# The paper_office experiment without a compass: the same office, route and noise, but robot.compass is
# null, so the log has no /compass/heading and no compass_link, and the heading must come from the OVT
# orientation alone (the paper assumes a compass; real logs mostly have none). /odom starts in a random
# frame of its own per seed (robot.odometry.frame_offset defaults to random), so the odometry yaw says
# nothing about the map's axes.
schema_version: 1
name: paper_office_nocompass
description: >-
  The paper_office route and noise with no compass on the robot: global localization from an unknown
  start whose heading only the sonar (OVT polar histograms) can tell; the odometry frame is a random
  rigid offset from the map frame.
map:
  file: ../data/paper_office.world
seed: 7
duration_s: 280
start: {x_m: 2.5, y_m: 6.0, yaw_deg: 0}
robot: {max_speed_mps: 0.5, compass: null}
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
expect:
  # The issue's goal for this scenario is paper_office's (converged within 15 m in >= 98 % of seeds, RMSE
  # after convergence <= 0.15 m); the first half is not met yet (README, "Real recorded logs and the two
  # methods"). These bounds guard what is reached with the heading filter (structure.filter; seeds 7-16:
  # converged 10/10, 7/10 within 15 m, held lock within 2.8-9.7 m, RMSE after convergence 0.12 m median,
  # 0.22 m max), so a change that makes it worse fails.
  histloc.converged_rate: {min: 0.9}
  histloc.held_lock_distance_m: {max: 15.0}
  histloc.position_rmse_converged_m.median: {max: 0.15}
