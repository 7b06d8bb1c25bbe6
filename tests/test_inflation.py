"""Knacke's filling time and the drag-area growth law."""

import pytest

from aero.inflation import Filling, filling_time


def test_filling_time():
  # ribbon, n = 14, D0 = 9.7 ft at 300 ft/s: 0.453 s (physics-data.md §4.4)
  assert filling_time(14, 9.7 * 0.3048, 300 * 0.3048) == pytest.approx(0.4527, abs=1e-4)
  with pytest.raises(ValueError):
    filling_time(14, 3.0, 0.0)


@pytest.mark.parametrize("j", [1.0, 2.0])
def test_growth(j):
  f = Filling(t0=1.0, t_f=0.5, exponent=j)
  assert f.weight(0.9) == (0.0, 0.0)
  assert f.weight(2.0) == (1.0, 0.0)
  w, wd = f.weight(1.25)
  assert w == pytest.approx(0.5 ** j)
  assert wd == pytest.approx(j * 0.5 ** (j - 1) / 0.5)
  assert f.end() == 1.5
