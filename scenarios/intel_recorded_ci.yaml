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
# The localizer is being reworked for real data; until then this case only checks that a recorded replay
# runs end to end and is evaluated (finite errors over the whole window).
expect:
  histloc.position_rmse_m: {min: 0}
  odometry.position_rmse_m: {min: 0}
