"""The plant protocol: every plant writes zero, is a context manager, is checked by check_plant.

The checker itself is tested on plants that break one rule each, so each of its checks can fail.
"""

from __future__ import annotations

import numpy as np
import pytest

from falconlfd.device import emulated_falcon
from falconlfd.plant import Plant, PlantBase, PlantError, Reading, check_plant
from falconlfd.safety import SafePlant, SafetyLimits, SafetyStop
from falconlfd.sim import FalconSimulator, SimConfig


class _Toy(PlantBase):
    """A minimal virtual-time plant with sensor noise; flags break one rule each."""

    dt = 0.001
    realtime = False
    name = "toy"

    def __init__(self, *, ignore_seed=False, steps_when_closed=False, zero_returns=None) -> None:
        self._rng = np.random.default_rng(0)
        self._k = 0
        self._closed = False
        self.ignore_seed = ignore_seed
        self.steps_when_closed = steps_when_closed
        self.zero_returns = zero_returns
        self.zeros = 0

    def reset(self, *, seed=None) -> Reading:
        if seed is not None and not self.ignore_seed:
            self._rng = np.random.default_rng(seed)
        self._k = 0
        self._closed = False
        return self._reading()

    def step(self, tau, leds: int = 0) -> Reading:
        if self._closed and not self.steps_when_closed:
            raise PlantError("toy is closed")
        self._k += 1
        return self._reading()

    def write_zero(self, leds: int = 0):
        self.zeros += 1
        return self.zero_returns

    def close(self) -> None:
        self._closed = True

    def _reading(self) -> Reading:
        return Reading(t=self._k * self.dt, ticks=tuple(int(v) for v in self._rng.integers(-5, 5, 3)))


def test_the_checker_passes_a_conforming_plant():
    toy = _Toy()
    check_plant(toy)
    assert toy._closed and toy.zeros >= 2


@pytest.mark.parametrize("flaw, match", [
    ({"ignore_seed": True}, "not deterministic for seed 0"),
    ({"steps_when_closed": True}, "a closed plant accepted a step"),
    ({"zero_returns": 1}, r"write_zero\(\) must return None"),
])
def test_the_checker_catches_each_breach(flaw, match):
    with pytest.raises(AssertionError, match=match):
        check_plant(_Toy(**flaw))


def test_the_checker_names_what_is_missing():
    class NoZero:
        dt, realtime, name = 0.001, False, "no zero"

        def reset(self, *, seed=None):
            return Reading(0.0, (0, 0, 0))

        def step(self, tau, leds=0):
            return Reading(0.001, (0, 0, 0))

        def close(self):
            pass

    assert not isinstance(NoZero(), Plant)
    with pytest.raises(AssertionError, match=r"does not implement the Plant protocol \(missing write_zero, "
                                             r"__enter__, __exit__, unwrapped\)"):
        check_plant(NoZero())


def test_the_simulator_is_deterministic_for_a_seed_and_writes_zero():
    sim = FalconSimulator(SimConfig(noise_ticks=0.7), seed=3)
    runs = []
    for _ in range(2):
        r0 = sim.reset(seed=11)
        runs.append([r0] + [sim.step(np.array([20.0, -10.0, 5.0])) for _ in range(30)])
    assert runs[0] == runs[1]
    sim.reset(seed=12)
    assert [sim.step(np.array([20.0, -10.0, 5.0])) for _ in range(30)] != runs[0][1:]
    sim.step(np.array([300.0, 300.0, 300.0]))
    sim.write_zero()
    assert np.all(sim.step(np.zeros(3)).truth["tau"] == 0.0)
    check_plant(FalconSimulator(SimConfig(noise_ticks=0.7, latency=2), seed=3))


def test_with_closes_a_plant_also_after_an_error():
    with FalconSimulator() as sim:
        sim.reset()
        sim.step(np.zeros(3))
    with pytest.raises(PlantError, match="closed"):
        sim.step(np.zeros(3))
    with pytest.raises(RuntimeError, match="inside"):  # the exception goes through, the plant is closed
        with FalconSimulator() as sim2:
            sim2.reset()
            raise RuntimeError("inside")
    with pytest.raises(PlantError, match="closed"):
        sim2.step(np.zeros(3))
    with SafePlant(FalconSimulator()) as safe:
        safe.reset()
    with pytest.raises(PlantError):
        safe.step(np.zeros(3))


def test_safety_wrappers_expose_unwrapped_and_store_nothing_on_the_plant():
    sim = FalconSimulator(seed=0)
    before = set(vars(sim))
    inner = SafePlant(sim, SafetyLimits())
    outer = SafePlant(inner, SafetyLimits())
    assert sim.unwrapped is sim and inner.unwrapped is sim and outer.unwrapped is sim
    inner.reset()
    with pytest.raises(SafetyStop):
        inner.step(np.array([np.nan, 0.0, 0.0]))
    assert set(vars(sim)) == before  # the latch lives in the safety layer, not on the plant
    assert SafePlant(sim).latched is not None  # and still survives a new wrapper
    inner.rearm()
    assert SafePlant(sim).latched is None
    check_plant(SafePlant(FalconSimulator(seed=0)))  # deterministic through the wrapper


def test_every_plant_passes_the_checker():
    # the simulator, the wrapped simulator, the emulated Falcon in virtual time (a device:
    # not reproducible across resets) and wrapped; the real-time, USB and MuJoCo plants are
    # checked in their own test modules
    for plant in (FalconSimulator(seed=0), SafePlant(FalconSimulator(seed=1)),
                  emulated_falcon(seed=0), SafePlant(emulated_falcon(seed=0, homed=True))):
        check_plant(plant)


def test_the_real_time_wrapper_conforms_and_forwards():
    from falconlfd.app._devices import RealtimeSim
    from falconlfd.plant import RealTimePlant
    from falconlfd.play.session import RealTime

    assert RealtimeSim is RealTimePlant and RealTime is RealTimePlant  # one wrapper
    sim = FalconSimulator(seed=0)
    rt = RealTimePlant(sim)
    assert rt.realtime and rt.unwrapped is sim and rt.dt == sim.dt
    check_plant(rt, deterministic=True)  # real time in name only: the physics repeats for a seed
    assert sim._closed
