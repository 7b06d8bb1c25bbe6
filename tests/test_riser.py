"""Riser: tension only, K (L - L0) when taut, damping that never pushes."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from aero import riser as law
from runner.case import load_case
from runner.forces import installed
from runner.simulate import Simulation
from tests.conftest import write_case

FORCE_FREE = """
name = "riser_statics"
[switches]
gravity = false
parachute_aero = false
spv_aero = false
apparent_mass = false
"""


def test_tension_law():
  k, l0, c = 2e4, 5.0, 200.0
  assert law.tension(k, 4.0, l0, c, +1.0) == (0.0, 0.0, 0.0)
  assert law.tension(k, 4.0, l0, c, -1.0) == (0.0, 0.0, 0.0)
  assert law.tension(k, 5.001, l0, c, +1.0)[0] == pytest.approx(220.0)
  assert law.tension(k, 5.001, l0, c, -1.0)[0] == 0.0  # not -180: no compression
  assert law.tension(k, 5.1, l0, c, -1.0)[0] == pytest.approx(1800.0)


def test_damping_coefficient_is_a_fraction_of_critical():
  k, m1, m2 = 27000.0, 4.5, 450.0
  mu = m1 * m2 / (m1 + m2)
  assert law.damping_coefficient(1.0, k, m1, m2) == pytest.approx(2 * np.sqrt(k * mu))


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
  return Simulation(load_case(write_case(tmp_path_factory.mktemp("riser"), FORCE_FREE)))


def _place(sim, length: float, rate: float) -> None:
  """SPV at rest at the origin, nose up; the confluence point `length` below the attach point,
  moving away (rate > 0) along the riser."""
  m, d = sim.m, sim.d
  mujoco.mj_resetData(m, d)
  d.time = 1.0  # after the mortar stroke
  la = sim.spv_geom.attach_distance
  ls = sim.chute_geom.confluence_distance
  d.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]
  d.qpos[7:14] = [0, 0, -la - length - ls, 1, 0, 0, 0]
  d.qvel[:] = 0
  d.qvel[8] = -rate


def _spv_force(sim, length, rate):
  _place(sim, length, rate)
  with installed(sim.forces):
    mujoco.mj_forward(sim.m, sim.d)
  tid = sim.forces.tendon
  assert sim.d.ten_length[tid] == pytest.approx(length, abs=1e-9)
  assert sim.d.ten_velocity[tid] == pytest.approx(rate, abs=1e-9)
  return sim.d.qfrc_passive[:3].copy()


def test_no_force_when_slack(sim):
  l0 = sim.forces.l0
  for rate in (-5.0, 0.0, 5.0):
    assert np.all(_spv_force(sim, 0.9 * l0, rate) == 0.0)
    assert np.all(_spv_force(sim, l0 - 1e-6, rate) == 0.0)


def test_spring_when_taut(sim):
  l0, k = sim.forces.l0, sim.forces.k
  f = _spv_force(sim, l0 + 0.05, 0.0)
  assert f[:2] == pytest.approx([0, 0], abs=1e-9)
  assert -f[2] == pytest.approx(k * 0.05, rel=1e-9)  # pulls the SPV toward the chute (down)


def test_damping_adds_while_lengthening_and_never_pushes(sim):
  l0, k, c = sim.forces.l0, sim.forces.k, sim.forces.c
  assert c > 0
  f = _spv_force(sim, l0 + 0.01, 2.0)
  assert -f[2] == pytest.approx(k * 0.01 + c * 2.0, rel=1e-9)
  f = _spv_force(sim, l0 + 0.01, -100.0)  # damping would exceed the spring: clamped at zero
  assert f[2] == pytest.approx(0.0, abs=1e-9)
