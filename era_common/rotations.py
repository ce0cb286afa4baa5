"""Rotations and poses: unit quaternions (scalar first, ``wxyz``, as MuJoCo and the wire), 3x3
matrices and 4x4 homogeneous transforms. Rotation matrices map child-frame coordinates to
parent-frame ones (``world_R_tool``); angles in radians."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from era_common.kinematics import rotation_error


def matrix_to_wxyz(rot: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a 3x3 rotation matrix."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot, dtype=float).reshape(9))
    return quat


def wxyz_to_matrix(wxyz) -> np.ndarray:
    """The 3x3 rotation of a quaternion (scalar first; normalised here)."""
    w, x, y, z = np.asarray(wxyz, dtype=float) / np.linalg.norm(wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def pose_matrix(position_m, wxyz) -> np.ndarray:
    """The 4x4 transform of a position (m) and a quaternion (wxyz)."""
    T = np.eye(4)
    T[:3, :3] = wxyz_to_matrix(wxyz)
    T[:3, 3] = np.asarray(position_m, dtype=float)
    return T


def axis_angle_matrix(axis, angle_rad: float) -> np.ndarray:
    """The rotation by ``angle_rad`` about the unit ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1.0 - math.cos(angle_rad)) * (K @ K)


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """The angle (rad, 0..pi) of the rotation between two orientations."""
    return float(np.linalg.norm(rotation_error(R_a, R_b)))


def slerp_matrix(R_from: np.ndarray, R_to: np.ndarray, s: float) -> np.ndarray:
    """The orientation a fraction ``s`` (0..1) of the way from ``R_from`` to ``R_to``, about one fixed
    axis at a constant rate (the geodesic; the shorter way round)."""
    rotvec = rotation_error(R_to, R_from)  # world frame: R_to = exp(rotvec) R_from
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.array(R_to, dtype=float)
    return axis_angle_matrix(rotvec / angle, s * angle) @ R_from
