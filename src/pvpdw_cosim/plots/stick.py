"""The biped's points for drawing, from the FMU's outputs (hip position) and the angles.

Geometry of model/CONVENTIONS.md: a foot's arc is centred on its leg axis, l - R from the hip;
the torso's centre of mass is l_T from the hip along theta3. This is kinematics for pictures
only; the dynamics stay in the FMU.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np


@dataclass
class Pose:
    hip: np.ndarray
    stance_centre: np.ndarray   # arc centre C1 of the stance foot
    swing_centre: np.ndarray    # arc centre C2 of the swing foot
    torso: np.ndarray           # torso centre of mass
    theta1: float
    theta2: float
    R: float


def pose(x_hip: float, y_hip: float, theta1: float, theta2: float, theta3: float,
         p: Mapping[str, float]) -> Pose:
    l, R = p["a"] + p["b"], p["R"]
    hip = np.array([x_hip, y_hip])
    def axis(th):
        return np.array([np.sin(th), np.cos(th)])
    return Pose(hip=hip, stance_centre=hip - (l - R) * axis(theta1),
                swing_centre=hip - (l - R) * axis(theta2),
                torso=hip + p["l_T"] * axis(theta3), theta1=theta1, theta2=theta2, R=R)


def foot_arc(centre: np.ndarray, theta: float, R: float, n: int = 24) -> np.ndarray:
    """The semicircle of a foot: centre + R (the leg's downward axis turned by +-90 deg)."""
    down = np.arctan2(-np.cos(theta), -np.sin(theta))
    ang = down + np.linspace(-np.pi / 2, np.pi / 2, n)
    return centre[:, None] + R * np.vstack([np.cos(ang), np.sin(ang)])


def leg_outline(hip: np.ndarray, centre: np.ndarray, theta: float, R: float,
                closed: bool = False) -> list[np.ndarray]:
    """Polylines of a leg: hip -> arc centre, and the foot's semicircle (closed across its
    flat side when `closed`)."""
    arc = foot_arc(centre, theta, R)
    if closed:
        arc = np.hstack([centre[:, None], arc, centre[:, None]])
    return [np.hstack([hip[:, None], centre[:, None]]), arc]


def draw(ax, ps: Pose, colors=("C0", "C1"), torso_color="k", lw: float = 1.5,
         alpha: float = 1.0, swap: bool = False, torso: bool = True, closed: bool = False) -> None:
    """Draw a pose; `swap` exchanges the two legs' colours (to follow each physical leg)."""
    c_stance, c_swing = colors[::-1] if swap else colors
    for centre, th, c in ((ps.swing_centre, ps.theta2, c_swing),
                          (ps.stance_centre, ps.theta1, c_stance)):
        for xy in leg_outline(ps.hip, centre, th, ps.R, closed):
            ax.plot(xy[0], xy[1], color=c, lw=lw, alpha=alpha, solid_capstyle="round")
    if torso:
        ax.plot([ps.hip[0], ps.torso[0]], [ps.hip[1], ps.torso[1]], color=torso_color, lw=lw * 1.6,
                alpha=alpha, solid_capstyle="round")
        ax.plot(*ps.torso, "o", color=torso_color, ms=4 * lw, alpha=alpha)
    ax.plot(*ps.hip, "o", color="0.3", ms=2.5 * lw, alpha=alpha)
