"""Recorded logs into histloc: CARMEN logs and ROS 1 bags to histloc's ROS 2 MCAP topics, and occupancy
maps built from corrected scans (DESIGN.md "Real recorded logs").

Stage-level package: it imports ``maps``, ``log`` and ``errors`` only. Modules:

* :mod:`~histloc_cli.recorded.carmen` -- streaming CARMEN log parser (old ``FLASER``/``RLASER`` and new
  ``ROBOTLASER1/2``, ``RAWLASER1..4``, ``ODOM``, ``TRUEPOS``, ``PARAM``; plain, gzip or bzip2), with the
  repair of unpadded microsecond stamps;
* :mod:`~histloc_cli.recorded.truth` -- pairing the corrected log's scans with the raw log's by their
  range values, and the truth carried along odometry between paired scans;
* :mod:`~histloc_cli.recorded.sonar_from_laser` -- a Pioneer 2DX pseudo-sonar ring derived from a laser;
* :mod:`~histloc_cli.recorded.clock` -- the odometry's clock offset against the laser's, from the scans;
* :mod:`~histloc_cli.recorded.writer` -- :class:`~histloc_cli.recorded.writer.RecordedLog` to and from
  MCAP, windows of it;
* :mod:`~histloc_cli.recorded.importer` -- ``histloc import carmen`` as a library call;
* :mod:`~histloc_cli.recorded.rosbag1` -- ``histloc import rosbag1`` (through the ``rosbags`` package);
* :mod:`~histloc_cli.recorded.mapping` -- ``histloc map from-log``: a counting occupancy map;
* :mod:`~histloc_cli.recorded.replay` -- recorded cases for ``histloc regress``.
"""

#: Version of the importers; stored in every imported log's metadata (``importer_version``). Raise it when
#: the bytes an importer writes for the same input change.
IMPORTER_VERSION = "3"
