"""The drogue sequence: phases, events and peak loads, advanced between steps.

Phases, in order:
  mortar           [0, stroke): the pack is driven out of the tube; no air on it.
  bag              the pack flies on a slack riser, with the bag's drag.
  reefed_inflation from line stretch (the riser first reaches its unstretched length), the
                   canopy fills from the bag to the reefed stage in t_f = n D0 / v_ls.
  reefed           filled to the reefed drag area.
  full_inflation   from disreef (a time in the case), fills to full open, t_f = n D0 / v.
  full             full open, until aft cover release or the end time.
A run also ends when the SPV reaches the ground (altitude 0, sea level): event ground_impact.
Scheduled times (disreef, release) take effect at the first step boundary at or after them;
line stretch is found between steps from the start-of-step states and its time interpolated, so
the filling is scheduled from the interpolated time (the force lags it by up to two steps, 2 ms
at the default step, against a filling time of about 0.1 s).
If the disreef time comes before line stretch (a slow deployment), the event
`disreef_before_line_stretch` is raised and the canopy fills straight to full open at line
stretch. A disreef during the reefed filling fills from the part-filled canopy.

Peak riser tensions, per phase window:
  snatch            the first local maximum of tension after line stretch; its window closes
                    at the local minimum that follows (or when the riser goes slack);
  reefed_inflation  the maximum after the snatch window and before disreef;
  full_inflation    the maximum from disreef to the end.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from aero.inflation import Filling, filling_time
from runner.forces import CanopyState


@dataclass
class Peak:
  tension: float = 0.0
  t: float | None = None

  def offer(self, tension: float, t: float) -> None:
    if self.t is None or tension > self.tension:
      self.tension, self.t = tension, t


@dataclass
class Sequence:
  """Event logic of one drogue run.

  Attributes:
    canopy: the CanopyState the force callback reads.
    stages: {"bag", "reefed", "full"} -> StageCoefficients.
    fill: {"reefed": (n, j), "full": (n, j)}.
    nominal_diameter: D0 (m). unstretched_length: L0 of the riser (m).
    stroke_end: end of the mortar stroke (s). disreef: s. release: s or None. end_time: s or None.
  """

  canopy: CanopyState
  stages: dict
  fill: dict
  nominal_diameter: float
  unstretched_length: float
  stroke_end: float
  disreef: float
  release: float | None
  end_time: float | None
  phase: str = "mortar"
  events: list = field(default_factory=list)
  peaks: dict = field(default_factory=lambda: {k: Peak() for k in
                                               ("snatch", "reefed_inflation", "full_inflation")})
  done: bool = False
  _prev: dict | None = None
  _snatch: str = "closed"  # "rising" to the first maximum, "falling" to the next minimum
  _last_tension: float = 0.0
  _disreef_early: bool = False

  def event(self, name: str, t: float, **detail) -> dict:
    ev = {"name": name, "t_s": t, **detail}
    self.events.append(ev)
    return ev

  def _fill(self, to: str, t0: float, speed: float) -> Filling:
    n, j = self.fill[to]
    f = Filling(t0=t0, t_f=filling_time(n, self.nominal_diameter, speed), exponent=j)
    self.canopy.start_filling(self.stages[to], f)
    return f

  def advance(self, snap: dict, t_next: float) -> list[dict]:
    """Updates phases from the state `snap` at its time, and the schedule for `t_next`.

    Args:
      snap: the ForceModel snapshot at the start of the step just taken.
      t_next: d.time after the step (s).
    Returns:
      The events raised (each a dict with name and t_s).
    """
    new = []
    t = snap["t"]
    tension = snap["tension"]
    prev = self._prev
    if self.phase == "mortar" and t_next >= self.stroke_end - 1e-9:
      self.canopy.aero_on = True
      self.phase = "bag"
      new.append(self.event("mortar_exit", t_next))
    if self.phase == "bag" and snap["length"] > self.unstretched_length:
      if prev is not None and prev["length"] < snap["length"]:
        f = (self.unstretched_length - prev["length"]) / (snap["length"] - prev["length"])
        t_ls = prev["t"] + f * (t - prev["t"])
        # the airspeed at line stretch: the last sample before it, because the snatch changes
        # the canopy's speed by up to a few % per step after it (reference/, docs/verification.md)
        v = prev["parachute"]["speed"]
      else:
        t_ls = t
        v = snap["parachute"]["speed"]
      to = "full" if self._disreef_early else "reefed"
      fl = self._fill(to, t_ls, v)
      self.phase = "reefed_inflation"
      self._snatch = "rising"
      new.append(self.event("line_stretch", t_ls, parachute_airspeed_m_s=v,
                            filling_time_s=fl.t_f))
    if self.phase == "bag" and not self._disreef_early and t_next >= self.disreef - 1e-9:
      self._disreef_early = True
      new.append(self.event("disreef_before_line_stretch", t_next))
    if self.phase == "reefed_inflation" and self._disreef_early:
      self.phase = "full_inflation"
    if self.phase == "reefed_inflation" and t_next >= self.canopy.filling.end():
      self.phase = "reefed"
      new.append(self.event("reefed_open", self.canopy.filling.end()))
    if self.phase in ("reefed_inflation", "reefed") and t_next >= self.disreef - 1e-9:
      v = snap["parachute"]["speed"]
      fl = self._fill("full", t_next, v)
      self.phase = "full_inflation"
      new.append(self.event("disreef", t_next, parachute_airspeed_m_s=v, filling_time_s=fl.t_f))
    if self.phase == "full_inflation" and t_next >= self.canopy.filling.end():
      self.phase = "full"
      new.append(self.event("full_open", self.canopy.filling.end()))
    self._track_peaks(snap, tension, t)
    if snap["spv"]["pos"][2] <= 0.0:
      new.append(self.event("ground_impact", t))
      self.done = True
    elif self.release is not None and t_next >= self.release - 1e-9:
      new.append(self.event("aft_cover_release", t_next))
      self.done = True
    elif self.end_time is not None and t_next >= self.end_time - 1e-9:
      new.append(self.event("end", t_next))
      self.done = True
    self._prev = snap
    return new

  def _track_peaks(self, snap: dict, tension: float, t: float) -> None:
    if self.phase in ("mortar", "bag"):
      return
    last, self._last_tension = self._last_tension, tension
    if self._snatch == "rising":
      pk = self.peaks["snatch"]
      if pk.t is None or tension >= pk.tension:
        pk.offer(tension, t)
        return
      self._snatch = "falling"
    if self._snatch == "falling":
      if tension > last or tension == 0.0:
        self._snatch = "closed"
      else:
        return
    if self.phase in ("reefed_inflation", "reefed"):
      self.peaks["reefed_inflation"].offer(tension, t)
    elif self.phase in ("full_inflation", "full"):
      self.peaks["full_inflation"].offer(tension, t)
