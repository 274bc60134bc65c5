# Recorded case: 300 s windows of the real Freiburg building 079 log (C. Stachniss, Radish; 1 062 s of
# 360-beam laser and wheel odometry, data/datasets/fr079) on data/maps/fr079_from_log.yaml, the occupancy
# map `histloc map from-log` builds from the corrected log (0.05 m). The truth is the corrected log's
# poses, paired to the raw scans by their range values. Seeds 0-9 start the window at ten offsets spread
# over the log (the localizer is told nothing of the start).
schema_version: 1
name: fr079_recorded
description: >-
  Real data: 300 s windows of the Freiburg 079 laser log (360 beams), unknown start, no compass, on the map built from its corrected log.
map:
  file: ../data/maps/fr079_from_log.yaml
seed: 0
duration_s: 300
recorded:
  carmen: ../data/datasets/fr079/fr079.clf.bz2
  truth: ../data/datasets/fr079/fr079-corrected.log.gz
  start_offsets_s: [0, 76, 152, 228, 304, 380, 456, 532, 608, 684]   # seed s starts at offsets[s % 10]
# The issue's laser targets and where both methods stand: README, "Real recorded logs"; run both with
# --method histloc,mcl. The bounds are the issue's laser targets per window, all of which every window
# meets (this machine, 2026-12-17, after the importer's repair of this log's odometry and of its clock:
# held lock after 0.6 m median, 3.6 m max; RMSE after the lock 0.045 m median, 0.048 m max; 0 % more than
# 1 m off after it; 0 s at level OK while more than 1 m off, 1.0 s before the new-track rule for laser
# logs).
expect:
  histloc.held_lock_distance_m: {max: 20.0}
  histloc.position_rmse_after_lock_m: {max: 0.15}
  histloc.fraction_over_1m_after_lock: {max: 0.01}
  histloc.confidently_wrong_s: {max: 2.0}
  odometry.position_rmse_m: {min: 0}
