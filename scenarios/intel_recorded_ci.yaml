# A recorded case, small enough for CI: 75 s windows of the real Intel Research Lab log (D. Haehnel; laser
# and wheel odometry, data/datasets/intel), replayed through the localizer on the GMapping-built map. The
# truth is the corrected log's poses, paired to the raw scans by their range values. Each seed starts the
# window at another point of the run (start_offsets_s[seed % 2] after the first true pose); the localizer
# is told nothing of the start.
schema_version: 1
name: intel_recorded_ci
description: >-
  Real data: 75 s windows of the Intel lab laser log, localized on the GMapping map of the same building.
map:
  file: ../data/maps/intel_lab_gfs.yaml
seed: 0
duration_s: 75
recorded:
  carmen: ../data/datasets/intel/intel.clf.bz2
  truth: ../data/datasets/intel/intel-corrected.log.gz
  start_offsets_s: [300, 1500]
# The laser targets of the real-data work, per window: a held lock (error < 0.5 m, then < 1 m for 10 m of
# travel) early, centimetre tracking after it, and never level OK while more than 1 m off (measured on this
# machine: held lock after 0.14 / 0.02 m, RMSE after it 0.049 / 0.051 m, 0 s confidently wrong).
expect:
  histloc.held_lock_distance_m: {max: 10.0}
  histloc.position_rmse_after_lock_m: {max: 0.15}
  histloc.confidently_wrong_s: {max: 2.0}
  odometry.position_rmse_m: {min: 0}
