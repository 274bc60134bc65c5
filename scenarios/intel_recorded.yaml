# Recorded case: 300 s windows of the real Intel Research Lab log (D. Haehnel, Radish; 2 691 s of laser
# and wheel odometry, data/datasets/intel) on the GMapping-built map data/maps/intel_lab_gfs.yaml. The
# truth is the corrected log's 910 poses, paired to the raw scans by their range values and carried along
# odometry between them. Seeds 0-9 start the window at the ten
# offsets below, spread over the log (the localizer is told nothing of the start).
schema_version: 1
name: intel_recorded
description: >-
  Real data: 300 s windows of the Intel lab laser log (180 beams), unknown start, no compass, on the GMapping map of the building.
map:
  file: ../data/maps/intel_lab_gfs.yaml
seed: 0
duration_s: 300
recorded:
  carmen: ../data/datasets/intel/intel.clf.bz2
  truth: ../data/datasets/intel/intel-corrected.log.gz
  start_offsets_s: [0, 230, 460, 690, 920, 1150, 1380, 1610, 1840, 2070]   # seed s starts at offsets[s % 10]
# The issue's laser targets and where both methods stand: README, "Real recorded logs"; run both with
# --method histloc,mcl. The bounds are the issue's laser targets per window, met on all ten windows (this
# machine, 2026-12-16: held lock after 0.15 m median, 4.6 m max; RMSE after it 0.047 m median, 0.057 m
# max; never more than 1 m off after it; never at level OK while more than 1 m off).
expect:
  histloc.held_lock_distance_m: {max: 20.0}
  histloc.position_rmse_after_lock_m: {max: 0.15}
  histloc.fraction_over_1m_after_lock: {max: 0.01}
  histloc.confidently_wrong_s: {max: 2.0}
  odometry.position_rmse_m: {min: 0}
