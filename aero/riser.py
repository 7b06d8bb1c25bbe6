"""The riser: a tension-only elastic line with clamped damping.

Force law ([48] of the paper, made one-sided; `../shared/design/equations.md` [37]-[49]):

    T = max(0, K (L - L0) + c dL/dt)   if L > L0,   else 0,

with K = EA / L0 the axial stiffness of the unstretched riser (N/m), L the length of the riser
path (m), L0 its unstretched length (m) and c a viscous damping coefficient (N s/m). T > 0 is
tension: it pulls the two ends toward each other along the path.

In MuJoCo the elastic part is the spatial tendon's dead-band spring (`springlength="0 L0"`,
`stiffness="K"`), which is exactly K max(0, L - L0) and adds no constraint. MuJoCo's own tendon
damping acts in the dead band too (a slack riser would push), so the damping is added here, in
the callback, and clamped so that the total stays >= 0 (mujoco-notes.md §1).
"""

from __future__ import annotations

import math


def stiffness(axial_stiffness: float, unstretched_length: float) -> float:
  """Spring constant K = EA / L0 (N/m) from EA (N) and L0 (m)."""
  return axial_stiffness / unstretched_length


def damping_coefficient(ratio: float, k: float, m1: float, m2: float) -> float:
  """c = 2 zeta sqrt(K mu) (N s/m): a damping ratio zeta of the two-mass riser mode.

  Args:
    ratio: zeta, fraction of critical damping (-).
    k: spring constant (N/m).
    m1, m2: the masses at the two ends (kg); mu = m1 m2 / (m1 + m2).
  """
  mu = m1 * m2 / (m1 + m2)
  return 2.0 * ratio * math.sqrt(k * mu)


def tension(k: float, length: float, unstretched: float, c: float,
            rate: float) -> tuple[float, float, float]:
  """Riser tension.

  Args:
    k: spring constant (N/m).
    length: current path length L (m); unstretched: L0 (m).
    c: damping coefficient (N s/m); rate: dL/dt (m/s).
  Returns:
    (total T, elastic K (L - L0), damping part) in N; all 0 when slack, T >= 0 always.
  """
  x = length - unstretched
  if x <= 0.0:
    return 0.0, 0.0, 0.0
  fk = k * x
  fd = max(c * rate, -fk)
  return fk + fd, fk, fd


def apply_tendon_force(m, d, tendon_id: int, force: float) -> None:
  """Adds a tension `force` (N, > 0 pulls the ends together) along a tendon to d.qfrc_passive.

  Uses the sparse tendon Jacobian of MuJoCo 4.0 (ten_J_rowadr, ten_J_rownnz, ten_J_colind).
  """
  a = m.ten_J_rowadr[tendon_id]
  n = m.ten_J_rownnz[tendon_id]
  cols = m.ten_J_colind[a:a + n]
  d.qfrc_passive[cols] -= force * d.ten_J[a:a + n]
