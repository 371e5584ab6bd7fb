"""The emulated drive on its own (state machine, axis), and its coupling to the sbj_sim plant."""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import canopen
import pytest
from sbj_driver.cia402 import DriveState
from sbj_driver.config import DriverConfig
from sbj_driver.emulator import DriveEmulator, EmulatedAxis
from sbj_driver.units import Units
from sbj_model.limits import PaddleLimits


@pytest.fixture
def drive() -> DriveEmulator:
    """Return an emulated drive on an unconnected network (no bus needed for the hooks)."""
    config = DriverConfig()
    axis = EmulatedAxis(PaddleLimits(), 0.001, 0.0, 0.1)
    emulated = DriveEmulator(canopen.Network(), 1, str(config.drive_eds), Units(config), axis)
    emulated.state = DriveState.SWITCH_ON_DISABLED
    return emulated


def command(drive: DriveEmulator, *words: int) -> DriveState:
    for word in words:
        drive.node.set_data(0x6040, 0, word.to_bytes(2, 'little'))
    return drive.state


def test_the_power_state_machine(drive: DriveEmulator) -> None:
    assert command(drive, 0x06) is DriveState.READY_TO_SWITCH_ON
    assert command(drive, 0x07) is DriveState.SWITCHED_ON
    assert command(drive, 0x0F) is DriveState.OPERATION_ENABLED
    assert command(drive, 0x07) is DriveState.SWITCHED_ON  # disable operation
    assert command(drive, 0x0F, 0x06) is DriveState.READY_TO_SWITCH_ON  # shutdown
    assert command(drive, 0x07, 0x0F, 0x02) is DriveState.QUICK_STOP_ACTIVE
    assert command(drive, 0x0F) is DriveState.QUICK_STOP_ACTIVE  # option code 2: no way back
    assert command(drive, 0x00) is DriveState.SWITCH_ON_DISABLED  # disable voltage


def test_fault_reset_acts_on_the_rising_edge_of_bit_7(drive: DriveEmulator) -> None:
    drive.fault(0x2310)
    assert drive.state is DriveState.FAULT and drive.error_code == 0x2310
    assert command(drive, 0x06) is DriveState.FAULT  # no reset without bit 7
    assert command(drive, 0x80) is DriveState.SWITCH_ON_DISABLED
    assert drive.error_code == 0
    drive.fault(0x8611)
    assert command(drive, 0x80) is DriveState.FAULT  # bit 7 still set: no rising edge
    assert command(drive, 0x00, 0x80) is DriveState.SWITCH_ON_DISABLED


def test_only_csp_is_accepted_as_mode(drive: DriveEmulator) -> None:
    from canopen.sdo import SdoAbortedError

    drive.node.set_data(0x6060, 0, bytes([8]))
    assert drive.mode == 8
    with pytest.raises(SdoAbortedError):
        drive.node.set_data(0x6060, 0, bytes([1]))


def test_quick_stop_brakes_on_the_ramp_then_disables(drive: DriveEmulator) -> None:
    drive.node.set_data(0x6060, 0, bytes([8]))
    command(drive, 0x06, 0x07, 0x0F)
    for k in range(100):  # accelerate toward 0.15 m
        drive.node.set_data(0x607A, 0, drive.units.counts_of(0.1 + 0.4e-3 * k)
                            .to_bytes(4, 'little', signed=True))
        drive.latch()
        drive.move()
    speed = drive.axis.v
    assert speed > 0.3
    command(drive, 0x02)
    steps = 0
    while drive.state is DriveState.QUICK_STOP_ACTIVE:
        drive.move()
        steps += 1
    assert drive.state is DriveState.SWITCH_ON_DISABLED and drive.axis.v == 0.0
    # 0x6085 is 20 m/s^2 in the EDS: speed / 20 m/s^2, to a period.
    assert steps == pytest.approx(speed / 20.0 / 1e-3, abs=2)


def test_the_axis_follows_a_limited_demand_without_falling_behind() -> None:
    from sbj_model.limits import LimiterState, PaddleLimiter

    limits = PaddleLimits()
    demand = PaddleLimiter(limits, LimiterState(0.1, 0.0))
    motor = dataclasses.replace(limits, v_max=3.6, a_max=30.0)
    axis = EmulatedAxis(motor, 1e-3, 0.0005, 0.1)
    worst = 0.0
    for k in range(2000):  # bang-bang at the acceleration limit between the stroke's ends
        target = 0.28 if (k // 40) % 2 else -0.1
        setpoint = demand.step(target, 1e-3, 10.0 if target > 0 else -10.0)
        axis.follow(round(setpoint.position * 1e6) / 1e6)
        worst = max(worst, abs(setpoint.position - axis.z))
    assert worst < 0.2e-3


def test_the_plant_world_reproduces_the_axis_motion_and_swings_the_pendulum() -> None:
    from sbj_driver.emulator.plant_world import PlantWorld
    from sbj_model import load_params

    params = load_params()
    amplitude = math.radians(20)
    world = PlantWorld(params, 1e-3, start_amplitude_rad=amplitude, paddle_m=0.1, t0=50.0)
    assert world.t == pytest.approx(50.0)
    # Released at rest one period before t0 (see PlantWorld): 2e-6 rad of swing by then.
    assert world.pendulum_angle() == pytest.approx(amplitude, abs=1e-5)
    z, v = 0.1, 0.0
    for k in range(400):
        a = 15.0 * math.cos(k * 0.02) - 200.0 * (z - 0.1) - 20.0 * v
        z, v = z + (v + 0.5 * a * 1e-3) * 1e-3, v + a * 1e-3
        world.advance([(z, v)])
        state = world.plant.state
        assert state[2] == pytest.approx(z, abs=1e-9) and state[3] == pytest.approx(v, abs=1e-9)
    assert world.t == pytest.approx(50.4)
    assert world.pendulum_angle() < amplitude - math.radians(1.0)  # it swings down


def test_the_emulator_couples_drive_encoder_and_plant(rig_factory: Any) -> None:
    """The driver, through the emulator, measures the plant's pendulum as it swings."""
    from sbj_driver.emulator.plant_world import PlantWorld
    from sbj_model import load_params

    rig = rig_factory()
    world = PlantWorld(load_params(), rig.config.period_s,
                       start_amplitude_rad=math.radians(20), paddle_m=0.1, t0=time.time())
    with rig.emulator.locked():
        rig.emulator.world = world  # swap the clamped world for the plant before bring-up
    rig.controller.bring_up()
    rig.wait(lambda: len(rig.samples) > 60, 2.0, 'samples')
    samples = list(rig.samples)
    resolution = 2 * math.pi / rig.config.encoder_counts_per_rev
    phis = [s.phi for s in samples]
    assert max(phis) <= math.radians(20) + resolution
    assert phis[-1] < phis[0] - math.radians(0.5)  # released at +20 deg: swinging down
    # Velocities from counts agree with the angle's change (the shared estimator).
    first, last = samples[20], samples[-1]
    mean_rate = (last.phi - first.phi) / (last.stamp_s - first.stamp_s)
    assert min(first.phi_dot, last.phi_dot) - 0.05 < mean_rate < max(first.phi_dot,
                                                                   last.phi_dot) + 0.05
    snapshot = rig.emulator.snapshot()
    assert snapshot['angle_rad'] == pytest.approx(rig.controller.measurement.phi, abs=0.01)
