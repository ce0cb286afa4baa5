"""How far the prediction is from the telemetry: the blade-tip pose and the tool camera's picture.

* ``model_error(joint_state)``: the ground model's blade-tip pose for the telemetered joint angles
  (``era_common.kinematics`` forward kinematics) against the blade-tip pose the same
  ``P/tm/joint_states`` sample reports (``tool``). Zero, to rounding, while the ground model is the
  onboard arm; an onboard model error (``era-sim --joint-offset``) shows here at once, settled or not.
* ``ssim`` and ``mean_abs_error``: a predicted picture against the real one (grey levels 0..255);
  ``pixel_of`` and ``offset_px``: where a world point shows in a picture, from the picture's own
  camera pose (its meta or attachment: ``position``, ``wxyz``, ``fovy_deg``, ``width``, ``height``),
  and how far apart it shows in two pictures. On this scene (a flat, evenly coloured blanket, the
  blade fixed in the tool camera's view) SSIM stays high for a picture whose blanket is a few
  pixels off: the offset of the blanket spot under the blade says what an operator aligning the
  blade would see.

Conventions: world frame (= the arm-base D-H frame 0), metres, radians; quaternions unit, scalar first.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from era_common.kinematics import forward_kinematics, rotation_error
from era_common.rotations import wxyz_to_matrix

#: SSIM's constants (Wang, Bovik, Sheikh, Simoncelli 2004): an 11x11 Gaussian window of sigma 1.5,
#: K1 = 0.01 and K2 = 0.03 of the 255 grey levels.
SSIM_WINDOW_PX = 11
SSIM_SIGMA_PX = 1.5
SSIM_C1 = (0.01 * 255) ** 2
SSIM_C2 = (0.03 * 255) ** 2


@dataclass(frozen=True)
class PoseDifference:
    """Between two blade-tip poses: the distance of their positions (m) and the angle between their
    orientations (rad)."""

    position_m: float
    angle_rad: float


def pose_difference(world_T_a: np.ndarray, position_m, wxyz) -> PoseDifference:
    """``world_T_a`` (4x4) against the pose (``position_m``, ``wxyz``)."""
    dp = np.asarray(world_T_a[:3, 3], dtype=float) - np.asarray(position_m, dtype=float)
    angle = np.linalg.norm(rotation_error(world_T_a[:3, :3], wxyz_to_matrix(wxyz)))
    return PoseDifference(float(np.linalg.norm(dp)), float(angle))


def predicted_tip_error(q_rad, position_m, wxyz) -> PoseDifference:
    """The ground model's blade tip at joint angles ``q_rad`` (the ghost's, when it was sent) against a
    telemetered blade-tip pose."""
    return pose_difference(forward_kinematics(q_rad), position_m, wxyz)


def model_error(joint_state: dict) -> PoseDifference:
    """The ground model's blade tip at a ``P/tm/joint_states`` sample's ``position`` against the
    sample's own ``tool`` pose."""
    tool = joint_state["tool"]
    return predicted_tip_error(joint_state["position"], tool["position"], tool["wxyz"])


def grey(image) -> np.ndarray:
    """A picture as float64 grey levels 0..255: JPEG bytes, a BGR image or a grey one."""
    if isinstance(image, bytes | bytearray | memoryview):
        image = cv2.imdecode(np.frombuffer(image, np.uint8), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise ValueError("not a decodable image")
    image = np.asarray(image)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image.astype(np.float64)


def ssim(a, b) -> float:
    """Mean structural similarity of two pictures of the same size (1: identical; Wang et al. 2004,
    Gaussian-weighted, on grey levels; the border is included, as a blur that reflects it)."""
    x, y = grey(a), grey(b)
    if x.shape != y.shape:
        raise ValueError(f"pictures of different sizes: {x.shape} and {y.shape}")

    def blur(img: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(img, (SSIM_WINDOW_PX, SSIM_WINDOW_PX), SSIM_SIGMA_PX)

    mu_x, mu_y = blur(x), blur(y)
    var_x = blur(x * x) - mu_x * mu_x
    var_y = blur(y * y) - mu_y * mu_y
    cov = blur(x * y) - mu_x * mu_y
    num = (2 * mu_x * mu_y + SSIM_C1) * (2 * cov + SSIM_C2)
    den = (mu_x * mu_x + mu_y * mu_y + SSIM_C1) * (var_x + var_y + SSIM_C2)
    return float(np.mean(num / den))


def mean_abs_error(a, b) -> float:
    """Mean absolute grey-level difference of two pictures of the same size (0..255)."""
    x, y = grey(a), grey(b)
    if x.shape != y.shape:
        raise ValueError(f"pictures of different sizes: {x.shape} and {y.shape}")
    return float(np.mean(np.abs(x - y)))


def pixel_of(meta: dict, point_m) -> tuple[float, float] | None:
    """(column, row) in pixels (0, 0 the top-left corner) where the world point ``point_m`` shows in a
    picture with this ``meta`` (MuJoCo's camera frame: looking along -z, image up +y, right +x;
    a pinhole with ``fovy_deg`` over ``height``, square pixels); None when it lies behind the camera."""
    R = wxyz_to_matrix(meta["wxyz"])
    x, y, z = R.T @ (np.asarray(point_m, dtype=float) - np.asarray(meta["position"], dtype=float))
    if z >= 0:
        return None
    focal_px = meta["height"] / 2 / np.tan(np.radians(meta["fovy_deg"]) / 2)
    return float(meta["width"] / 2 + focal_px * x / -z), float(meta["height"] / 2 - focal_px * y / -z)


def offset_px(meta_a: dict, meta_b: dict, point_m) -> float:
    """How far apart (px) the world point ``point_m`` shows in two pictures (nan when behind either camera)."""
    a, b = pixel_of(meta_a, point_m), pixel_of(meta_b, point_m)
    if a is None or b is None:
        return float("nan")
    return float(np.hypot(a[0] - b[0], a[1] - b[1]))
