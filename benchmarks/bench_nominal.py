"""Benchmark: the nominal Queen Match case, and its cost per step against a bare mj_step.

Run: python benchmarks/bench_nominal.py [--repeat N] [--models native,python]

Prints, for each force model (run.force_model), as the median over N repeats (default 5), in
one process so that every figure is on the same machine state:
  - wall time of the whole nominal case (16.5 s of sim), with and without the MCAP log;
  - its cost per step, and its ratio to a bare mj_step of the same model (same integrator, no
    callback, the same number of steps, a Python loop over mujoco.mj_step);
and, for the native model, the cost of one callback call, and the breakdown of a logged run by
differences of whole runs: without a log (the compiled loop and the Python boundary work),
with the log's messages taken out (the logged samples' buffer and snapshots), without the
/scene message, and whole.
Wall times are Simulation.run's own (the model is compiled before; the native library is
built before the first repeat, see docs/native.md for the build's cost).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import mujoco

from chutedyn.runner.case import load_case
from chutedyn.runner.simulate import Simulation

NOMINAL = Path(__file__).resolve().parents[1] / "cases" / "queen_match" / "nominal.toml"
#: issue 16's figure is at the fixed 0.5 ms step (33,000 steps); the shipped nominal takes the
#: adaptive step (0.25 ms fine, 5 ms settled), which the compiled loop does not run
FIXED_STEP = {"run.timestep": "0.5 ms", "run.settled_timestep": False}


def bare_steps(case, n: int) -> float:
  """Seconds for n bare mj_step calls (Python loop) of the case's model, no callback."""
  sim = Simulation(case)
  m, d = sim.m, sim.d
  t0 = time.perf_counter()
  for _ in range(n):
    mujoco.mj_step(m, d)
  return time.perf_counter() - t0


def callback_steps(case, n: int) -> float:
  """Seconds for n mj_step calls (Python loop) with the case's native callback installed
  (every call a later-stage one: no riser update or filling advance), from the same start."""
  from chutedyn.runner.forces import installed
  sim = Simulation(load_case(case, {**FIXED_STEP, "run.force_model": "native"})
                   if isinstance(case, Path)
                   else case)
  m, d = sim.m, sim.d
  with installed(sim.forces):
    t0 = time.perf_counter()
    for _ in range(n):
      mujoco.mj_step(m, d)
    return time.perf_counter() - t0


def full_run(case, log: bool) -> tuple[float, int]:
  sim = Simulation(case)
  if log:
    with tempfile.TemporaryDirectory() as tmp:
      s = sim.run(tmp)
  else:
    s = sim.run(None)
  return s["wall_s"], s["steps"]


def logged_variant(case, variant: str) -> float:
  """Simulation.run wall time (s) of a logged run with part of the logging taken out:
  "no /scene" (SceneBuilder.update returns an empty scene) or "no messages"
  (Simulation._log_state does nothing: what is left is the compiled loop's sample buffer and
  the snapshots of the logged samples, and the file's set-up and close)."""
  from chutedyn.runner import scene
  saved = scene.SceneBuilder.update, Simulation._log_state
  if variant == "no /scene":
    scene.SceneBuilder.update = lambda self, t, snap: {"deletions": [], "entities": []}
  elif variant == "no messages":
    Simulation._log_state = lambda self, *a, **k: None
  try:
    return full_run(case, True)[0]
  finally:
    scene.SceneBuilder.update, Simulation._log_state = saved


def main() -> None:
  ap = argparse.ArgumentParser()
  ap.add_argument("--repeat", type=int, default=5)
  ap.add_argument("--models", default="native,python")
  args = ap.parse_args()
  models = args.models.split(",")
  base = load_case(NOMINAL, FIXED_STEP)
  steps = full_run(base, False)[1]
  results = {}
  for fm in models:
    case = load_case(NOMINAL, {**FIXED_STEP, "run.force_model": fm})
    full_run(case, False)  # warm-up: the native build, caches
    kinds = ["bare", "log", "no log"]
    if fm == "native":
      kinds += ["no messages", "no /scene", "callback"]
    runs = {k: [] for k in kinds}
    for _ in range(args.repeat):  # interleaved, so that every figure sees the same load
      for k in kinds:
        if k == "bare":
          runs[k].append(bare_steps(base, steps))
        elif k == "log":
          runs[k].append(full_run(case, True)[0])
        elif k == "no log":
          runs[k].append(full_run(case, False)[0])
        elif k == "callback":
          runs[k].append(callback_steps(NOMINAL, steps))
        else:
          runs[k].append(logged_variant(case, k))
    results[fm] = {k: statistics.median(v) for k, v in runs.items()}
  sim_t = steps * base.run.timestep
  print(f"nominal case: {steps} steps = {sim_t:.1f} s of sim, dt = {base.run.timestep * 1e3:g} ms, "
        f"{base.run.integrator}; medians of {args.repeat}, each model's runs interleaved with "
        f"a bare mj_step of the same model (Python loop, no callback)")
  for fm, r in results.items():
    b = r["bare"]
    print(f"force model {fm!r} (bare mj_step beside it: {b / steps * 1e6:.1f} us/step):")
    for k, label in (("log", "whole run with MCAP log"), ("no log", "whole run, no log")):
      print(f"  {label:26s} {r[k]:7.3f} s wall  {r[k] / steps * 1e6:6.1f} us/step  "
            f"ratio to bare mj_step {r[k] / b:5.2f} x")
  if "native" in results:
    r = results["native"]
    b = r["bare"]
    print(f"native callback alone (mj_step in a Python loop with it installed): "
          f"{r['callback'] / steps * 1e6:.1f} us/step, {(r['callback'] - b) / steps / 4 * 1e6:.2f} "
          f"us per call (4 calls per RK4 step)")
    print("native, where the time of a logged run goes (differences of whole-run medians):")
    parts = [("compiled loop and boundary work (no log)", r["no log"]),
             ("logged samples' buffer and snapshots", r["no messages"] - r["no log"]),
             ("log messages other than /scene", r["no /scene"] - r["no messages"]),
             ("/scene message", r["log"] - r["no /scene"])]
    for k, v in parts:
      print(f"  {k:44s} {v:6.3f} s  {v / steps * 1e6:6.1f} us/step  {v / b:4.2f} x bare")
  if "native" in results and "python" in results:
    rn, rp = results["native"], results["python"]
    print(f"speed-up native over python: {rp['log'] / rn['log']:.1f} x with log, "
          f"{rp['no log'] / rn['no log']:.1f} x without")


if __name__ == "__main__":
  main()
