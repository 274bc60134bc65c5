image: intel_from_log.pgm
resolution: 0.05
origin:
- -20.9
- -24.25
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
