# Recorded case: 300 s windows of the real Freiburg building 079 log (C. Stachniss, Radish; 1 062 s of
# 360-beam laser and wheel odometry, data/datasets/fr079) on data/maps/fr079_from_log.yaml, the occupancy
# map `histloc map from-log` builds from the corrected log (0.05 m). The truth is the corrected log's
# poses, paired to the raw scans by their range values. Each seed starts its window at an offset drawn
# from the seed (the localizer is told nothing of the start).
schema_version: 1
name: fr079_recorded
description: >-
  Real data: 300 s windows of the Freiburg 079 laser log, unknown start, on the map built from its
  corrected log.
map:
  file: ../data/maps/fr079_from_log.yaml
seed: 1
duration_s: 300
recorded:
  carmen: ../data/datasets/fr079/fr079.clf.bz2
  truth: ../data/datasets/fr079/fr079-corrected.log.gz
# Minimal on purpose while the localizer is reworked for real data: the replay runs and is evaluated.
expect:
  histloc.position_rmse_m: {min: 0}
  odometry.position_rmse_m: {min: 0}
