"""The emulator rig of the driver's core tests: controller, cycle and emulator on a virtual bus."""

from __future__ import annotations

from collections.abc import Callable, Iterator
import dataclasses
import math
import threading
import time
from typing import Any

import pytest


@dataclasses.dataclass
class Rig:
    """One driver core against one emulator, on a virtual channel of its own."""

    config: Any
    emulator: Any
    network: Any
    controller: Any
    cycle: Any
    events: list[tuple[str, str]]
    samples: list[Any]

    def wait(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Poll condition until true; fail naming what did not happen."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout_s} s waiting for {what}; '
                                     f'controller {self.controller.status()}, emulator '
                                     f'{self.emulator.snapshot()}, events {self.events[-5:]}')
            time.sleep(0.002)

    def records_between(self, t0: float, t1: float) -> list[Any]:
        """Return the emulator's latched targets with SYNC times in [t0, t1]."""
        return [r for r in self.emulator.records() if t0 <= r.t <= t1]


def realtime(start: Callable[[], Any]) -> Any:
    """Run start() in a thread with SCHED_FIFO priority 10 where allowed; return its result.

    The threads it starts (canopen's notifiers, the cycle) inherit the priority, as in the
    driver's cycle process (cycle_priority); the test's own thread keeps the normal scheduler.
    On a machine whose other users keep both cores busy, normal priority gives the cycle stalls
    of 10 ms and more (docs/benchmarks.md).
    """
    from sbj_driver.cycle import set_realtime

    result: list[Any] = []
    failure: list[BaseException] = []

    def run() -> None:
        set_realtime(10)
        try:
            result.append(start())
        except BaseException as err:
            failure.append(err)

    thread = threading.Thread(target=run, name='rig-start')
    thread.start()
    thread.join()
    if failure:
        raise failure[0]
    return result[0]


def make_rig(*, angle_rad: float = 0.0, servo_lag_s: float = 0.0005,
             emulator_overrides: dict[str, Any] | None = None, **overrides: Any) -> Rig:
    """Build and start (cycle running, drive not yet brought up) a rig."""
    import canopen
    from sbj_driver.config import CanConfig, DriverConfig
    from sbj_driver.controller import DriveController
    from sbj_driver.cycle import CanCycle
    from sbj_driver.emulator import ClampedWorld, Emulator, EmulatorConfig, virtual_channel

    channel = virtual_channel('test')
    # Generous silence limit: a loaded test machine must not trip the watchdog by accident
    # (the silence tests set their own).
    overrides.setdefault('watchdog_silent_cycles', 40)
    config = DriverConfig(can=CanConfig('virtual', channel), **overrides)
    emulator_config = dict(servo_lag_s=servo_lag_s, record_targets=50_000)
    emulator_config.update(emulator_overrides or {})
    emulator_driver_config = emulator_config.pop('driver_config', config)
    emulator = Emulator(emulator_driver_config, ClampedWorld(config.period_s, angle_rad),
                        EmulatorConfig(**emulator_config),
                        bus_kwargs={'interface': 'virtual', 'channel': channel})
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.05
    events: list[tuple[str, str]] = []
    samples: list[Any] = []
    controller = DriveController(network, config, on_sample=samples.append,
                                 on_event=lambda level, text: events.append((level, text)))
    cycle = CanCycle(network.sync, controller, config.cycle_rate_hz,
                     lead_cycles=config.csp_lead_cycles)

    def start() -> None:
        emulator.connect()
        network.connect(interface='virtual', channel=channel)
        cycle.start()

    realtime(start)
    return Rig(config, emulator, network, controller, cycle, events, samples)


def close_rig(rig: Rig) -> None:
    """Stop the cycle and leave the bus (both ends)."""
    try:
        rig.cycle.stop()
    finally:
        rig.network.disconnect()
        rig.emulator.disconnect()


@pytest.fixture
def rig_factory() -> Iterator[Callable[..., Rig]]:
    """Yield make_rig; every rig made is closed after the test."""
    made: list[Rig] = []

    def factory(**kwargs: Any) -> Rig:
        rig = make_rig(**kwargs)
        made.append(rig)
        return rig

    yield factory
    for rig in made:
        close_rig(rig)


@pytest.fixture
def rig(rig_factory: Callable[..., Rig]) -> Rig:
    """Return a rig whose drive is brought up (OPERATION ENABLED, holding 0.10 m)."""
    made = rig_factory()
    made.controller.bring_up()
    return made


def cosine_trajectory(start_s: float, duration_s: float, *, z0: float = 0.10,
                      depth: float = 0.03, frequency_hz: float = 1.5, knot_s: float = 0.01
                      ) -> Any:
    """Return z = z0 - depth (1 - cos(w t)) from rest at z0, knots every knot_s (cubic)."""
    from sbj_model.trajectory import PaddleTrajectory

    n = round(duration_s / knot_s)
    w = 2.0 * math.pi * frequency_hz
    t = [k * knot_s for k in range(n + 1)]
    z = [z0 - depth * (1.0 - math.cos(w * tk)) for tk in t]
    v = [-depth * w * math.sin(w * tk) for tk in t]
    return PaddleTrajectory.from_points(start_s, t, z, v)


@pytest.fixture
def cosine() -> Callable[..., Any]:
    """Return cosine_trajectory."""
    return cosine_trajectory
