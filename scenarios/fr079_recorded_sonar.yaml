# The same windows as fr079_recorded.yaml, with the laser turned into a Pioneer 2DX front sonar ring.
# Recorded case: 300 s windows of the real Freiburg building 079 log (C. Stachniss, Radish; 1 062 s of
# 360-beam laser and wheel odometry, data/datasets/fr079) on data/maps/fr079_from_log.yaml, the occupancy
# map `histloc map from-log` builds from the corrected log (0.05 m). The truth is the corrected log's
# poses, paired to the raw scans by their range values. Seeds 0-9 start the window at ten offsets spread
# over the log (the localizer is told nothing of the start).
schema_version: 1
name: fr079_recorded_sonar
description: >-
  Real data: the Freiburg 079 log as 8 Pioneer front pseudo-sonars derived from its laser, unknown start, no compass.
map:
  file: ../data/maps/fr079_from_log.yaml
seed: 0
duration_s: 300
recorded:
  carmen: ../data/datasets/fr079/fr079.clf.bz2
  truth: ../data/datasets/fr079/fr079-corrected.log.gz
  sonar_from_laser: true   # 8 pseudo-sonars (min laser range in a 15 deg cone at each front sonar bearing)
  start_offsets_s: [0, 76, 152, 228, 304, 380, 456, 532, 608, 684]   # seed s starts at offsets[s % 10]
# The replay runs and is scored (the issue's targets and where each method stands: README, "Real
# recorded logs"); run both methods with --method histloc,mcl.
# The pseudo-sonar targets met so far are guarded (this machine, 2026-12-17, after the importer's repair
# of this log's odometry and of its clock: held lock within 30 m in 10 of 10 windows (median 10 m), RMSE
# after the lock 0.13 m and more than 1 m off after it 0 % in the median window (9 of 10 windows at both
# targets), level OK while more than 1 m off 0 s in every window); per window the tracking is not at its
# target yet (README).
expect:
  histloc.held_lock_distance_m.median: {max: 30.0}
  histloc.position_rmse_after_lock_m.median: {max: 0.20}
  histloc.fraction_over_1m_after_lock.median: {max: 0.02}
  histloc.confidently_wrong_s.median: {max: 5.0}
  histloc.confidently_wrong_s.max: {max: 2.0}
  odometry.position_rmse_m: {min: 0}
