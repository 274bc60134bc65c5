"""People the map does not have: discs walking fixed paths, seen by the sonar, waited for by the robot.

A person (``people[]`` in the scenario, :class:`histloc_cli.scenario.Person`) is a disc of ``radius_m``
whose centre moves along a polyline of waypoints at ``speed_mps``: it stands at the first waypoint until
``start_time_s``, then walks; with ``loop`` the polyline is closed (last waypoint back to the first) and
walked round and round, otherwise the person stays at the last waypoint. The position at time ``t`` is
exact (arc length ``s = speed * max(t - start, 0)``, taken modulo the loop length), so it does not depend
on any step size (:func:`people_positions`).

What the simulator does with them:

* *sonar* (:func:`_cast_people`): every ray of a cone is intersected exactly with every person's circle at
  the firing's own time, and the nearer of that hit and the grid hit (:mod:`~histloc_cli.simulate.raycast`)
  is the ray's range. A person reflects like a wall: the echo returns when the angle between the ray and
  the surface normal (from the circle's centre through the hit point) is within the critical angle, and a
  multipath echo is mirrored at the circle's tangent there (:mod:`~histloc_cli.simulate.sonar`);
* *motion* (:func:`_people_block`): the navigation does not know people (it plans on the world without
  them, as a planner working from the map would), and people do not avoid the robot (a person may walk
  through a robot that stands still). But the robot never moves *closer* to a person whose centre is
  nearer than ``reach_m + radius`` (``reach_m = robot.radius_m + navigation.clearance_m``): such a step
  keeps only its turn, so a blocked robot stops and waits until the person has walked on; moves that
  increase the distance stay allowed, so a robot that a person walked into can drive off.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from histloc_cli.jit import njit, njit_leaf
from histloc_cli.scenario import Person


@dataclass(frozen=True)
class PeopleTracks:
    """The people of a scenario as arrays (P people, W waypoints in all)."""

    waypoints_m: np.ndarray  # float64 (W, 2): every person's waypoints, person after person, frame map
    offsets: np.ndarray  # int64 (P + 1,): person p's waypoints are waypoints_m[offsets[p]:offsets[p + 1]]
    radius_m: np.ndarray  # float64 (P,)
    speed_mps: np.ndarray  # float64 (P,)
    start_time_s: np.ndarray  # float64 (P,)
    loop: np.ndarray  # bool (P,)

    @property
    def count(self) -> int:
        return int(self.radius_m.shape[0])

    @classmethod
    def from_config(cls, people: Sequence[Person]) -> PeopleTracks:
        lengths = [len(p.path) for p in people]
        return cls(
            waypoints_m=np.array(
                [(w.x_m, w.y_m) for p in people for w in p.path], dtype=np.float64
            ).reshape(-1, 2),
            offsets=np.concatenate([[0], np.cumsum(lengths, dtype=np.int64)]).astype(np.int64),
            radius_m=np.array([p.radius_m for p in people], dtype=np.float64),
            speed_mps=np.array([p.speed_mps for p in people], dtype=np.float64),
            start_time_s=np.array([p.start_time_s for p in people], dtype=np.float64),
            loop=np.array([p.loop for p in people], dtype=bool),
        )

    def path(self, p: int) -> np.ndarray:
        """float64 (n, 2): person ``p``'s waypoints."""
        return self.waypoints_m[self.offsets[p] : self.offsets[p + 1]]


def _vertices(path_m: np.ndarray, loop: bool) -> tuple[np.ndarray, np.ndarray]:
    """The polyline walked, as vertices (V, 2) (closed: the first again at the end, if ``loop`` and it has
    two waypoints or more) and the arc length at each vertex (V,)."""
    vertices = np.vstack([path_m, path_m[:1]]) if loop and path_m.shape[0] > 1 else path_m
    step = np.diff(vertices, axis=0)
    return vertices, np.concatenate([[0.0], np.cumsum(np.hypot(step[:, 0], step[:, 1]))])


def people_positions(tracks: PeopleTracks, t_s: np.ndarray) -> np.ndarray:
    """float64 (T, P, 2): every person's centre [m, frame map] at the times ``t_s`` (T,) [s since start]
    (module docstring): the arc length walked by then, interpolated linearly between the vertices."""
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    out = np.empty((t.shape[0], tracks.count, 2))
    for p in range(tracks.count):
        vertices, arc = _vertices(tracks.path(p), bool(tracks.loop[p]))
        total = float(arc[-1])
        if not total > 0.0:
            out[:, p, :] = vertices[0]
            continue
        s = tracks.speed_mps[p] * np.maximum(t - tracks.start_time_s[p], 0.0)
        s = np.mod(s, total) if tracks.loop[p] else np.minimum(s, total)
        out[:, p, 0] = np.interp(s, arc, vertices[:, 0])  # zero-length legs: equal neighbours, same point
        out[:, p, 1] = np.interp(s, arc, vertices[:, 1])
    return out


@njit_leaf
def _cast_people(
    people_xy: np.ndarray,
    people_radius_m: np.ndarray,
    x_m: float,
    y_m: float,
    dir_x: float,
    dir_y: float,
    max_range_m: float,
) -> tuple[float, float, float, float]:
    """Nearest person hit along one ray: ``(range_m, cos_incidence, normal_x, normal_y)``, or ``(inf, 0, 0,
    0)`` if no circle is hit within ``max_range_m``.

    ``people_xy``: float64 (P, 2) centres, ``people_radius_m`` float64 (P,), ``(dir_x, dir_y)`` a unit
    vector. With ``f = origin - centre``, ``b = f . d`` and ``c = |f|^2 - R^2`` the ray meets the circle at
    ``t = -b - sqrt(b^2 - c)`` when ``c > 0``, ``b < 0`` and ``b^2 >= c``; the unit normal there is
    ``(f + t d) / R`` and ``cos(incidence) = |d . n| = sqrt(b^2 - c) / R``. An origin inside a circle
    (``c <= 0``) reads range 0, head-on.
    """
    best = math.inf
    best_cos = 0.0
    best_nx = 0.0
    best_ny = 0.0
    for p in range(people_xy.shape[0]):
        fx = x_m - people_xy[p, 0]
        fy = y_m - people_xy[p, 1]
        r = people_radius_m[p]
        c = fx * fx + fy * fy - r * r
        if c <= 0.0:
            return 0.0, 1.0, -dir_x, -dir_y
        b = fx * dir_x + fy * dir_y
        if b >= 0.0:
            continue
        disc = b * b - c
        if disc < 0.0:
            continue
        root = math.sqrt(disc)
        t = -b - root
        if t < best and t <= max_range_m:
            best = t
            best_cos = root / r
            best_nx = (fx + t * dir_x) / r
            best_ny = (fy + t * dir_y) / r
    return best, best_cos, best_nx, best_ny


@njit
def _people_block(
    people_xy: np.ndarray,
    people_radius_m: np.ndarray,
    reach_m: float,
    x_m: float,
    y_m: float,
    next_x_m: float,
    next_y_m: float,
) -> bool:
    """True if moving the robot's centre from ``(x, y)`` to ``(next_x, next_y)`` brings it closer to a
    person whose centre (``people_xy`` float64 (P, 2), at the end of the step) is then nearer than
    ``reach_m + radius`` (module docstring)."""
    for p in range(people_xy.shape[0]):
        qx = people_xy[p, 0]
        qy = people_xy[p, 1]
        d_next = math.hypot(next_x_m - qx, next_y_m - qy)
        if d_next < reach_m + people_radius_m[p] and d_next < math.hypot(x_m - qx, y_m - qy):
            return True
    return False
