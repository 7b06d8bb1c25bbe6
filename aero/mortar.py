"""Mortar ejection of the deployment pack, and its reaction load on the vehicle.

Momentum balance (physics-data.md §6): the charge pushes the pack aft and the vehicle forward
with equal and opposite forces, along the mortar axis (the SPV's -z3), for the stroke time. The
muzzle velocity is the pack's velocity *relative to the tube* when it leaves, so the impulse is

    J = mu v_muzzle,   mu = m_pack m_spv / (m_pack + m_spv),

and chutedyn applies a constant force F = J / (k dt) over the k = round(t_stroke / dt) whole
steps of the stroke, so the impulse is exact whatever the step. (The vehicle recoils by
J / m_spv.)
Frame: the force on the pack is -F z3, on the SPV +F z3, both on the SPV axis, so the mortar
puts no moment on the SPV. During the stroke the pack is inside the tube and feels no air.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Mortar:
  """Constant-force mortar stroke.

  Attributes:
    muzzle_velocity: pack speed relative to the tube at the muzzle (m/s).
    stroke_time: duration of the stroke (s).
    pack_mass, vehicle_mass: the two masses (kg).
  """

  muzzle_velocity: float
  stroke_time: float
  pack_mass: float
  vehicle_mass: float

  @property
  def impulse(self) -> float:
    """J = mu v_muzzle (N s)."""
    mu = self.pack_mass * self.vehicle_mass / (self.pack_mass + self.vehicle_mass)
    return mu * self.muzzle_velocity

  @property
  def force(self) -> float:
    """Stroke force magnitude (N)."""
    return self.impulse / self.stroke_time

  def steps(self, dt: float) -> int:
    """Number of whole steps of length dt (s) in the stroke (at least 1)."""
    return max(1, int(round(self.stroke_time / dt)))

  def step_force(self, dt: float) -> float:
    """Force (N) held over `steps(dt)` whole steps, so that the impulse is exactly J."""
    return self.impulse / (self.steps(dt) * dt)
