"""The run summary (summary.json): events, peak loads, final state, cost.

Keys (SI units, named in each key):
  case, status ("complete" | "diverged" | "interrupted"), events [{name, t_s, ...}],
  peaks {snatch | reefed_inflation | full_inflation: {riser_tension_N, t_s}},
  final {t_s, altitude_m, speed_m_s, descent_rate_m_s, spv_angle_of_attack_deg,
         riser_tension_N, parachute_cds_m2, terminal_speed_m_s},
  mortar {impulse_N_s, force_N}, steps, wall_s, sim_s_per_wall_s, versions.
`final.terminal_speed_m_s` is the analytic equilibrium speed sqrt(2 m g / (rho CdS_total)) of the
whole system at the final altitude, with CdS_total the drogue's current drag area plus the SPV's
C_T3(0, Mach) S3 (Knacke, printed page 5-128).
"""

from __future__ import annotations

import math

import mujoco

import runner


def terminal_speed(sim, altitude: float, mach: float) -> float:
  """Analytic terminal speed (m/s) of the whole system at `altitude` (m), drogue full open."""
  rho = sim.atmosphere.density(altitude)
  veh = sim.vehicle
  cds = sim.canopy.stage_b.drag_area + veh.c_t(0.0, mach) * veh.reference_area
  mass = sim.case.spv.mass + sim.case.parachute.mass
  g = -sim.m.opt.gravity[2]
  return math.sqrt(2.0 * mass * g / (rho * cds)) if g > 0 else 0.0


def build_summary(sim, *, steps: int, wall_s: float, status: str) -> dict:
  """The summary dict of a finished (or stopped) Simulation."""
  seq = sim.sequence
  snap = sim.forces.snap
  d = sim.d
  final = {}
  if snap:
    spv = snap["spv"]
    vel = spv["vel"]
    final = {
        "t_s": snap["t"],
        "altitude_m": spv["pos"][2],
        "speed_m_s": math.sqrt(sum(v * v for v in vel)),
        "descent_rate_m_s": -vel[2],
        "spv_angle_of_attack_deg": math.degrees(spv["alpha"]),
        "riser_tension_N": snap["tension"],
        "parachute_cds_m2": snap["parachute"]["cds"],
        "terminal_speed_m_s": terminal_speed(sim, spv["pos"][2], spv["mach"]),
    }
  peaks = {name: {"riser_tension_N": pk.tension, "t_s": pk.t}
           for name, pk in seq.peaks.items() if pk.t is not None}
  sim_t = d.time
  return {
      "case": sim.case.name,
      "case_file": sim.case.path,
      "status": status,
      "events": seq.events,
      "peaks": peaks,
      "final": final,
      "mortar": {"impulse_N_s": sim.mortar.impulse,
                 "force_N": sim.mortar.step_force(sim.m.opt.timestep),
                 "stroke_time_s": sim.mortar.stroke_time},
      "steps": steps,
      "wall_s": wall_s,
      "sim_s_per_wall_s": sim_t / wall_s if wall_s > 0 else None,
      "versions": {"chutedyn": runner.__version__, "mujoco": mujoco.__version__},
  }


def format_summary(s: dict) -> str:
  """A short human-readable rendering of a summary dict."""
  lines = [f"case {s['case']}: {s['status']}, {s['steps']} steps in {s['wall_s']:.2f} s wall"]
  lines.append("events:")
  for ev in s["events"]:
    lines.append(f"  {ev['t_s']:8.3f} s  {ev['name']}")
  lines.append("peak riser tension:")
  for name, pk in s["peaks"].items():
    lines.append(f"  {name:18s} {pk['riser_tension_N'] / 1000:8.2f} kN at {pk['t_s']:.3f} s")
  f = s["final"]
  if f:
    lines.append(
        f"final (t = {f['t_s']:.2f} s): altitude {f['altitude_m']:.0f} m "
        f"({f['altitude_m'] / 0.3048:.0f} ft), speed {f['speed_m_s']:.1f} m/s, "
        f"descent {f['descent_rate_m_s']:.1f} m/s (terminal {f['terminal_speed_m_s']:.1f} m/s), "
        f"SPV angle of attack {f['spv_angle_of_attack_deg']:.1f} deg")
  return "\n".join(lines)
