"""Pflanz's opening-load estimate (Knacke, NWC TP 6575, printed pages 5-49 to 5-59).

A mass m decelerated horizontally, without gravity, by a canopy whose drag area grows as
CdS_0 (t / t_f)^j from line stretch at speed v0 feels a peak force

    F_max = X1 C_x q0 CdS_0,    q0 = rho v0^2 / 2,

where C_x is the infinite-mass opening-force coefficient (the drag-area overshoot) and X1 the
force-reduction factor, a function of the ballistic parameter

    A = 2 m / (rho CdS_0 v0 t_f)

and of j. Closed form (physics-data.md §4.3, generalised to any j > 0): with tau = t / t_f, the
momentum balance gives v0 / v = 1 + tau^(j+1) / ((j + 1) A), and F / (q0 CdS_0) =
tau^j (v / v0)^2 is largest where tau^(j+1) = (j + 1) A j / (j + 2), so

    X1 = tau*^j ((j + 2) / (2 j + 2))^2,  tau* = ((j + 1) A j / (j + 2))^(1 / (j + 1)),  if tau* < 1,
    X1 = 1 / (1 + 1 / ((j + 1) A))^2                                              otherwise
    (the peak comes at the end of filling).

For j = 1 this is (9/16) sqrt(2A/3) below A = 1.5; for j = 2, (4/9)(1.5 A)^(2/3) below A = 2/3.
"""

from __future__ import annotations


def ballistic_parameter(mass: float, rho: float, cds: float, speed: float, t_f: float) -> float:
  """Pflanz's A = 2 m / (rho CdS_0 v0 t_f) (-).

  Args:
    mass: decelerated mass (kg). rho: air density (kg/m^3). cds: steady drag area CdS_0 (m^2).
    speed: speed at the start of filling v0 (m/s). t_f: filling time (s).
  """
  return 2.0 * mass / (rho * cds * speed * t_f)


def force_reduction_factor(a: float, j: float) -> float:
  """Pflanz's X1 (-) for ballistic parameter `a` > 0 and growth exponent `j` > 0."""
  if a <= 0.0 or j <= 0.0:
    raise ValueError(f"X1 needs A > 0 and j > 0, got A = {a}, j = {j}")
  tau = ((j + 1.0) * a * j / (j + 2.0)) ** (1.0 / (j + 1.0))
  if tau < 1.0:
    return tau ** j * ((j + 2.0) / (2.0 * j + 2.0)) ** 2
  return 1.0 / (1.0 + 1.0 / ((j + 1.0) * a)) ** 2


def opening_force(x1: float, overshoot: float, q: float, cds: float) -> float:
  """F = X1 C_x q CdS (N), q in Pa and CdS in m^2."""
  return x1 * overshoot * q * cds
