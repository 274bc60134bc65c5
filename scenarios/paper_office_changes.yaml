# paper_office after a refurnishing, on a working day: the map (data/paper_office.world, /map in the log)
# is the old one, the simulated world is not. Furniture was moved (world_changes: the hall's sofa, a
# cabinet and a trolley in the corridors, a box in an office, the meeting-room table turned, a new desk in
# the open plan), and four people walk the corridors, the hall and the open plan (people). The sonar sees
# all of it; the localizer's map has none of it. The robot's navigation knows the furniture, not the
# people: it stops and waits when one is in its way.
schema_version: 1
name: paper_office_changes
description: >-
  The paper_office route in a world that no longer matches the map: moved furniture and people walking
  the corridors, the hall and the open-plan office; compass on, odometry in a random frame of its own.
map:
  file: ../data/paper_office.world
seed: 7
duration_s: 300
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
world_changes:
  - {type: clear, name: sofa (old place), x_m: 0.5, y_m: 3.3, size_x_m: 1.0, size_y_m: 2.8}
  - {type: box, name: sofa (new place), x_m: 1.3, y_m: 8.6, size_x_m: 2.4, size_y_m: 0.8}
  - {type: box, name: cabinet in the west corridor, x_m: 5.35, y_m: 24.1, size_x_m: 0.5, size_y_m: 1.0}
  - {type: box, name: boxes in an office, x_m: 1.8, y_m: 28.6, size_x_m: 0.5, size_y_m: 0.5}
  - {type: clear, name: meeting table (old place), x_m: 15.7, y_m: 28.0, size_x_m: 2.0, size_y_m: 2.6}
  - {type: box, name: meeting table (turned), x_m: 15.7, y_m: 28.0, size_x_m: 1.8, size_y_m: 2.4, yaw_deg: 15}
  - {type: box, name: trolley in the east corridor, x_m: 12.7, y_m: 34.5, size_x_m: 0.4, size_y_m: 0.8}
  - {type: box, name: new desk (open plan), x_m: 14.8, y_m: 46.3, size_x_m: 1.0, size_y_m: 0.6, yaw_deg: 20}
people:
  - name: walking up and down the west corridor
    speed_mps: 0.9
    path: [{x_m: 6.2, y_m: 11.0}, {x_m: 6.2, y_m: 39.0}]
  - name: walking up and down the east corridor
    speed_mps: 1.1
    start_time_s: 20
    path: [{x_m: 11.8, y_m: 38.5}, {x_m: 11.8, y_m: 11.0}]
  - name: round the entrance hall
    speed_mps: 0.7
    path: [{x_m: 3.5, y_m: 5.0}, {x_m: 12.0, y_m: 5.0}, {x_m: 12.0, y_m: 8.5}, {x_m: 3.5, y_m: 8.5}]
  - name: across the open plan
    speed_mps: 0.6
    start_time_s: 60
    path: [{x_m: 10.0, y_m: 47.3}, {x_m: 15.5, y_m: 47.3}]
expect:
  # the paper_office accuracy goals (DESIGN.md), now in a world the map does not match
  histloc.converged: true
  histloc.convergence_distance_m: {max: 15.0}
  histloc.converged_rate: {min: 0.98}
  histloc.position_rmse_converged_m: {max: 0.15}
