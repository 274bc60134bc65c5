"""The simulator: a scenario (YAML) in, the run's sensor data and ground truth out.

A Pioneer 2DX with a 16-sonar ring, wheel odometry and (unless ``robot.compass`` is null) an electronic
compass drives to the scenario's goals by gradient navigation on an occupancy-grid world, as in the
paper's test setup (§5). Modules:
``raycast`` (grid ray casting), ``sonar``, ``motion``, ``navigation``, ``odometry``, ``compass``,
``world`` (collisions), ``changes`` (what the map does not show: moved furniture), ``people`` (people
walking, seen by the sonar, waited for by the robot), ``engine`` (the main loop and :func:`simulate`).
Unlike a real robot's the simulation's hidden facts are known: the true pose, the odometry frame's offset
from the map (``robot.odometry``), the changed world; none of them is in the log's sensor topics.
"""

from histloc_cli.simulate.engine import simulate

__all__ = ["simulate"]
