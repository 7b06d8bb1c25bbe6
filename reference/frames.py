"""Frames, direction cosines and quaternions of the paper ([1], [2]).

Earth frame E (the paper's): X down-range, Y cross-range to the right, Z down, origin on the
ground. chutedyn's MuJoCo world W is x down-range, y left, z up: W = D E with D = diag(1, -1, -1)
(a half turn about X), so a point's altitude is -Z_E. Body axes are the same in both codes.

Quaternions q = (w, x, y, z), unit, rotate body vectors into the frame they are given in:
v_frame = R(q) v_body. The paper's direction-cosine matrix B (earth to body) is R(q)^T.
"""

from __future__ import annotations

import math

import numpy as np

#: E -> W (and W -> E): a half turn about the down-range axis.
D_WORLD = np.diag([1.0, -1.0, -1.0])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
  """Rotation matrix (3, 3), body to frame, of a quaternion (4,) (normalised here)."""
  w, x, y, z = q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
  return np.array([
      [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
  """Unit quaternion (4,), w >= 0, of a rotation matrix (3, 3) (Shepperd's method)."""
  tr = R[0, 0] + R[1, 1] + R[2, 2]
  k = int(np.argmax([tr, R[0, 0], R[1, 1], R[2, 2]]))
  if k == 0:
    s = 2.0 * math.sqrt(1.0 + tr)
    q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
  elif k == 1:
    s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
    q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
  elif k == 2:
    s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
    q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
  else:
    s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
    q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
  q = np.array(q)
  return q if q[0] >= 0 else -q


def quat_rate(q: np.ndarray, omega_body: np.ndarray) -> np.ndarray:
  """dq/dt (4,) = q (x) (0, omega) / 2 for body-frame rates omega (rad/s, (3,))."""
  w, x, y, z = q
  p, r_, s = omega_body
  return 0.5 * np.array([-x * p - y * r_ - z * s,
                         w * p + y * s - z * r_,
                         w * r_ + z * p - x * s,
                         w * s + x * r_ - y * p])


def dcm_from_euler(gamma: float, theta: float, phi: float) -> np.ndarray:
  """[1]: earth-to-body direction cosines B (3, 3), rotations gamma (Z), theta (Y), phi (X)."""
  cg, sg = math.cos(gamma), math.sin(gamma)
  ct, st = math.cos(theta), math.sin(theta)
  cp, sp = math.cos(phi), math.sin(phi)
  return np.array([
      [ct * cg, ct * sg, -st],
      [sp * st * cg - cp * sg, sp * st * sg + cp * cg, sp * ct],
      [cp * st * cg + sp * sg, cp * st * sg - sp * cg, cp * ct]])


def euler_from_dcm(B: np.ndarray) -> tuple[float, float, float]:
  """(gamma, theta, phi) in rad of an earth-to-body B (3, 3); the inverse of [1].

  theta in [-pi/2, pi/2]; at theta = +-90 deg gamma and phi are not separable (phi is set 0):
  the reason the state is a quaternion.
  """
  theta = -math.asin(max(-1.0, min(1.0, B[0, 2])))
  if abs(B[0, 2]) > 1.0 - 1e-12:
    return math.atan2(-B[1, 0], B[1, 1]), theta, 0.0
  return math.atan2(B[0, 1], B[0, 0]), theta, math.atan2(B[1, 2], B[2, 2])


def euler_rates(angles: tuple[float, float, float], omega_body) -> tuple[float, float, float]:
  """[2]: (gamma_dot, theta_dot, phi_dot) (rad/s) from body rates (P, Q, R) (rad/s)."""
  _, theta, phi = angles
  p, q, r = omega_body
  a = q * math.sin(phi) + r * math.cos(phi)
  return a / math.cos(theta), q * math.cos(phi) - r * math.sin(phi), p + a * math.tan(theta)


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
  """Angle (rad) of the rotation between two orientations (3, 3): the attitude difference."""
  c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
  # arccos loses precision near 0; use the axis-angle sine as well
  S = Ra.T @ Rb
  s = 0.5 * math.sqrt((S[2, 1] - S[1, 2]) ** 2 + (S[0, 2] - S[2, 0]) ** 2 + (S[1, 0] - S[0, 1]) ** 2)
  return math.atan2(s, c)
