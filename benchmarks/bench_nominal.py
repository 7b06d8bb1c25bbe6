"""Benchmark: the nominal Queen Match case, and its cost per step against a bare mj_step.

Run: python benchmarks/bench_nominal.py [--repeat N] [--models native,python]

Prints, for each force model (run.force_model), as the median over N repeats (default 5), in
one process so that every figure is on the same machine state:
  - wall time of the whole nominal case (16.5 s of sim), with and without the MCAP log;
  - its cost per step, and its ratio to a bare mj_step of the same model (same integrator, no
    callback, the same number of steps, a Python loop over mujoco.mj_step);
and, for the native model, the breakdown of a logged run: the compiled steps (callback and
loop), the steps handed back to Python (snapshot and boundary work) and the logging.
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
  sim = Simulation(load_case(case, {"run.force_model": "native"}) if isinstance(case, Path)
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


def breakdown(case) -> dict:
  """Seconds of one logged native run, by where they go (exclusive times: a function's own,
  less the timed functions it calls): the compiled loop (NativeLoop.run: mj_step with the C
  callback, and the loop's Python setup), the snapshots of the steps handed to Python and of
  the logged samples, the log (McapLog.write: serialising and the MCAP writer), the /scene
  message (SceneBuilder.update), the rest of Simulation._log_state, and the remainder (the
  Python boundary work of the handed-back steps). The timers' own cost, about 1 us a call,
  falls in the parts."""
  from chutedyn.runner import mcaplog, native, scene
  acc: dict = {}
  stack: list = []
  patches = [(native.NativeLoop, "run", "compiled loop"),
             (native.NativeForceModel, "_build_snap", "snapshots (samples, handed-back steps)"),
             (Simulation, "_log_state", "log: building the messages"),
             (scene.SceneBuilder, "update", "log: /scene message"),
             (mcaplog.McapLog, "write", "log: serialising, MCAP writer")]
  saved = []
  for cls, name, key in patches:
    f = getattr(cls, name)
    saved.append((cls, name, f))
    acc[key] = 0.0

    def timed(*a, _f=f, _k=key, **k):
      stack.append(0.0)
      t = time.perf_counter()
      try:
        return _f(*a, **k)
      finally:
        dt = time.perf_counter() - t
        child = stack.pop()
        acc[_k] += dt - child
        if stack:
          stack[-1] += dt
    setattr(cls, name, timed)
  try:
    sim = Simulation(case)
    with tempfile.TemporaryDirectory() as tmp:
      s = sim.run(tmp)
  finally:
    for cls, name, f in saved:
      setattr(cls, name, f)
  acc["rest (Python boundary work of handed-back steps)"] = s["wall_s"] - sum(acc.values())
  acc["whole run (timed)"] = s["wall_s"]
  return acc


def main() -> None:
  ap = argparse.ArgumentParser()
  ap.add_argument("--repeat", type=int, default=5)
  ap.add_argument("--models", default="native,python")
  args = ap.parse_args()
  models = args.models.split(",")
  base = load_case(NOMINAL)
  steps = None
  results = {}
  bare_all = []
  for fm in models:
    case = load_case(NOMINAL, {"run.force_model": fm})
    full_run(case, False)  # warm-up: the native build, caches
    runs_log = [full_run(case, True) for _ in range(args.repeat)]
    runs_nolog = [full_run(case, False) for _ in range(args.repeat)]
    steps = runs_log[0][1]
    bare = [bare_steps(base, steps) for _ in range(args.repeat)]  # interleaved with the runs
    bare_all += bare
    results[fm] = (statistics.median(r[0] for r in runs_log),
                   statistics.median(r[0] for r in runs_nolog), statistics.median(bare))
  sim_t = steps * base.run.timestep
  print(f"nominal case: {steps} steps = {sim_t:.1f} s of sim, dt = {base.run.timestep * 1e3:g} ms, "
        f"{base.run.integrator}; medians of {args.repeat}")
  w_bare_all = statistics.median(bare_all)
  print(f"  bare mj_step, same model: {w_bare_all:.3f} s wall, "
        f"{w_bare_all / steps * 1e6:.1f} us/step")
  for fm, (w_log, w_nolog, w_bare) in results.items():
    print(f"force model {fm!r}:")
    print(f"  whole run with MCAP log  {w_log:7.3f} s wall   {w_log / steps * 1e6:6.1f} us/step   "
          f"ratio to bare mj_step {w_log / w_bare:5.2f} x")
    print(f"  whole run, no log        {w_nolog:7.3f} s wall   "
          f"{w_nolog / steps * 1e6:6.1f} us/step   ratio to bare mj_step {w_nolog / w_bare:5.2f} x")
    print(f"  (bare mj_step measured beside it: {w_bare / steps * 1e6:.1f} us/step)")
  if "native" in results:
    pairs = [(bare_steps(base, steps), callback_steps(NOMINAL, steps)) for _ in range(args.repeat)]
    b0 = statistics.median(p[0] for p in pairs)
    cb = statistics.median(p[1] for p in pairs)
    print(f"native callback alone (mj_step in a Python loop with it installed, beside a bare "
          f"one): {cb / steps * 1e6:.1f} against {b0 / steps * 1e6:.1f} us/step, "
          f"{(cb - b0) / steps / 4 * 1e6:.2f} us per call (4 calls per RK4 step)")
    w_log, w_nolog, w_bare = results["native"]
    print("native, where the time of a logged run goes (medians above):")
    print(f"  compiled loop and boundary work (the run without a log) {w_nolog:6.3f} s "
          f"{w_nolog / steps * 1e6:6.1f} us/step  {w_nolog / w_bare:4.2f} x bare")
    print(f"  logging (with log less without)                        {w_log - w_nolog:6.3f} s "
          f"{(w_log - w_nolog) / steps * 1e6:6.1f} us/step  {(w_log - w_nolog) / w_bare:4.2f} x bare")
    acc = breakdown(load_case(NOMINAL, {"run.force_model": "native"}))
    logging = {k: v for k, v in acc.items() if k.startswith(("snapshots", "log:"))}
    total = sum(logging.values())
    print("  the logging's parts, shares by timers in one more logged run (the timers' own cost "
          "inflates that run):")
    for k, v in logging.items():
      print(f"    {k:40s} {v / total * 100:4.0f} %")
  if "native" in results and "python" in results:
    print(f"speed-up native over python: {results['python'][0] / results['native'][0]:.1f} x "
          f"with log, {results['python'][1] / results['native'][1]:.1f} x without")


if __name__ == "__main__":
  main()
