"""Odometry motion model for a differential drive, as AMCL's ``diff`` model samples it.

Probabilistic Robotics Table 5.6 (``sample_motion_model_odometry``): the odometry step from
x_bar_{t-1} to x_bar_t is decomposed into a rotation delta_rot1, a translation delta_trans and a rotation
delta_rot2; each particle draws its own noisy version

    rot1_hat  = delta_rot1  - N(0, alpha1 rot1^2 + alpha2 trans^2)
    trans_hat = delta_trans - N(0, alpha3 trans^2 + alpha4 (rot1^2 + rot2^2))
    rot2_hat  = delta_rot2  - N(0, alpha1 rot2^2 + alpha2 trans^2)

and moves by it. As AMCL (amcl_odom.cpp, ``ODOM_MODEL_DIFF``) two details differ from the book: delta_rot1
is 0 for steps shorter than 1 cm (the heading of a tiny displacement is noise), and the rotations in the
variances are taken modulo a half turn (``min(|rot|, |pi - rot|)``), so driving backwards is not modelled
as two half turns. The standard normal draws are passed in (``noise``), so the kernel is deterministic
and its twin in the tests can use the very same numbers.
"""

from __future__ import annotations

import math

import numpy as np

from histloc_cli.jit import njit

#: Steps shorter than this [m] have no meaningful direction: delta_rot1 = 0 (AMCL: 0.01 m).
MIN_TRANSLATION_FOR_HEADING_M = 0.01


def wrap_angle(a: float) -> float:
    """Angle [rad] in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def odometry_deltas(prev: np.ndarray, cur: np.ndarray) -> tuple[float, float, float, float, float]:
    """(delta_rot1, delta_trans, delta_rot2, rot1_noise, rot2_noise) of the odometry step prev -> cur.

    ``prev``, ``cur``: (3,) poses x [m], y [m], yaw [rad] in frame odom. Angles [rad], translation [m];
    the two ``*_noise`` are the rotations folded to at most a quarter turn, as AMCL uses them in the
    variances.
    """
    dx = float(cur[0] - prev[0])
    dy = float(cur[1] - prev[1])
    trans = math.hypot(dx, dy)
    rot1 = 0.0 if trans < MIN_TRANSLATION_FOR_HEADING_M else wrap_angle(math.atan2(dy, dx) - float(prev[2]))
    rot2 = wrap_angle(float(cur[2] - prev[2]) - rot1)
    rot1_noise = min(abs(rot1), abs(wrap_angle(rot1 - math.pi)))
    rot2_noise = min(abs(rot2), abs(wrap_angle(rot2 - math.pi)))
    return rot1, trans, rot2, rot1_noise, rot2_noise


@njit
def sample_motion_odometry(
    poses: np.ndarray,
    rot1: float,
    trans: float,
    rot2: float,
    rot1_noise: float,
    rot2_noise: float,
    alpha1: float,
    alpha2: float,
    alpha3: float,
    alpha4: float,
    noise: np.ndarray,
) -> None:
    """Move every particle by one noisy odometry step, in place (Table 5.6, AMCL diff model).

    ``poses``: float64 (N, 3) x [m], y [m], yaw [rad] in frame map; ``noise``: float64 (N, 3) standard
    normal draws for (rot1, trans, rot2). Yaw is left unwrapped (callers wrap when they need to).
    """
    sd_rot1 = math.sqrt(alpha1 * rot1_noise * rot1_noise + alpha2 * trans * trans)
    sd_trans = math.sqrt(
        alpha3 * trans * trans + alpha4 * (rot1_noise * rot1_noise + rot2_noise * rot2_noise)
    )
    sd_rot2 = math.sqrt(alpha1 * rot2_noise * rot2_noise + alpha2 * trans * trans)
    for i in range(poses.shape[0]):
        r1 = rot1 - sd_rot1 * noise[i, 0]
        tr = trans - sd_trans * noise[i, 1]
        r2 = rot2 - sd_rot2 * noise[i, 2]
        heading = poses[i, 2] + r1
        poses[i, 0] += tr * math.cos(heading)
        poses[i, 1] += tr * math.sin(heading)
        poses[i, 2] = heading + r2
