# The same windows as intel_recorded.yaml, with the laser turned into a Pioneer 2DX front sonar ring.
# Recorded case: 300 s windows of the real Intel Research Lab log (D. Haehnel, Radish; 2 691 s of laser
# and wheel odometry, data/datasets/intel) on the GMapping-built map data/maps/intel_lab_gfs.yaml. The
# truth is the corrected log's 910 poses, paired to the raw scans by their range values and carried along
# odometry between them. Seeds 0-9 start the window at the ten
# offsets below, spread over the log (the localizer is told nothing of the start).
schema_version: 1
name: intel_recorded_sonar
description: >-
  Real data: the Intel lab log as 8 Pioneer front pseudo-sonars derived from its laser, unknown start, no compass.
map:
  file: ../data/maps/intel_lab_gfs.yaml
seed: 0
duration_s: 300
recorded:
  carmen: ../data/datasets/intel/intel.clf.bz2
  truth: ../data/datasets/intel/intel-corrected.log.gz
  sonar_from_laser: true   # 8 pseudo-sonars (min laser range in a 15 deg cone at each front sonar bearing)
  start_offsets_s: [0, 230, 460, 690, 920, 1150, 1380, 1610, 1840, 2070]   # seed s starts at offsets[s % 10]
# The replay runs and is scored (the issue's targets and where each method stands: README, "Real
# recorded logs"); run both methods with --method histloc,mcl.
# The pseudo-sonar targets met so far are guarded (this machine, 2026-12-17: held lock within 30 m in 10 of
# 10 windows, RMSE after the lock 0.17 m in the median window, level OK while more than 1 m off 0 s in every
# window); per window the tracking after the lock is not at its target yet (README).
expect:
  histloc.held_lock_distance_m.median: {max: 30.0}
  histloc.position_rmse_after_lock_m.median: {max: 0.30}
  histloc.confidently_wrong_s.median: {max: 5.0}
  histloc.confidently_wrong_s.max: {max: 2.0}
  odometry.position_rmse_m: {min: 0}
