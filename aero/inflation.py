"""Canopy inflation: drag-area growth between two stages, after Knacke.

Source: Knacke, *Parachute Recovery Systems Design Manual*, NWC TP 6575 (1991), printed pages
5-43 (filling time t_f = n D0 / v, v the airspeed when filling starts) and 5-59 (Pflanz's
drag-area growth CdS(t) = CdS_0 (t / t_f)^j, j = 1 for ribbon canopies, 2 for solid cloth);
as transcribed in `../shared/research/physics-data.md` §4.1.

chutedyn fills from the drag area of the stage before (the deployment bag, or the reefed canopy)
to that of the stage after:

    CdS(t) = (1 - w) CdS_a + w CdS_b,   w = clip((t - t0) / t_f, 0, 1)^j.

The same weight w blends the two stages' coefficient tables, so the normal force and moment
grow with the drag area. This is the load-independent ("constant filling time") model of the
paper, which the paper names as the reason its reefed peaks look high.
"""

from __future__ import annotations

from dataclasses import dataclass


def filling_time(fill_constant: float, nominal_diameter: float, speed: float) -> float:
  """Knacke's filling time t_f = n D0 / v (s).

  Args:
    fill_constant: n (-).
    nominal_diameter: D0 (m).
    speed: airspeed when filling starts (m/s), > 0.
  """
  if speed <= 0.0:
    raise ValueError(f"filling_time: speed must be > 0, got {speed} m/s")
  return fill_constant * nominal_diameter / speed


@dataclass
class Filling:
  """One filling, from stage a to stage b.

  Attributes:
    t0: start time (s).
    t_f: filling time (s), > 0.
    exponent: growth exponent j (-), > 0.
  """

  t0: float
  t_f: float
  exponent: float

  def weight(self, t: float) -> tuple[float, float]:
    """(w, dw/dt in 1/s) at time t (s); w = 0 before t0 and 1 after t0 + t_f."""
    tau = (t - self.t0) / self.t_f
    if tau <= 0.0:
      return 0.0, 0.0
    if tau >= 1.0:
      return 1.0, 0.0
    j = self.exponent
    w = tau ** j
    return w, j * w / tau / self.t_f

  def end(self) -> float:
    """Time the drag area reaches the stage-b value (s)."""
    return self.t0 + self.t_f
