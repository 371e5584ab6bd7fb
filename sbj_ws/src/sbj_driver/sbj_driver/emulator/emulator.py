"""The drive emulator: the emulated drive and encoder on their own canopen Network, and the world.

On every SYNC the `Emulator` (in its network's notifier thread):

1. places the SYNC on the master's period grid (`SyncGrid`: the drive's clock) and catches the
   world up if periods were skipped (the pendulum swings on while the master is late);
2. lets the encoder and the drive answer with their synchronous TPDOs, the state at this SYNC;
3. lets the drive apply the RPDO received before the SYNC (controlword, target position);
4. moves the axis one period along the drive's CSP demand (interpolated from the SYNC's
   arrival: a late SYNC bends the demand, it never jumps) and advances the world with it.

Step 4 comes after the answers, so the world's cost (the plant: about 0.2 ms) does not delay
the SYNC-to-TPDO round trip. Tests run it on python-can's virtual bus in the driver's process;
`ros2 run sbj_driver driver_node --ros-args -p emulate:=true` runs it in the CAN cycle's process.
"""

from __future__ import annotations

from collections.abc import Iterator
import contextlib
import dataclasses
import itertools
import logging
import math
import os
import threading
import time
from typing import Any

import canopen
from sbj_model.limits import PaddleLimits

from sbj_driver.cia402 import NMT_COB_ID, SYNC_COB_ID
from sbj_driver.config import DriverConfig, EncoderSource
from sbj_driver.emulator.devices import (
    DriveEmulator,
    EncoderEmulator,
    FaultKind,
    TargetRecord,
)
from sbj_driver.emulator.sync_grid import SyncGrid
from sbj_driver.emulator.world import BallSnapshot, EmulatedAxis, World
from sbj_driver.units import Units

__all__ = ['Emulator', 'EmulatorConfig', 'virtual_channel']

logger = logging.getLogger(__name__)

_channels = itertools.count(1)
_YIELD_S = 1e-4
"""Pause between the answers to a SYNC and the world's step [s] (GIL hand-over)."""


def virtual_channel(prefix: str = 'sbj') -> str:
    """Return a virtual CAN channel name unique to this call (one per test or run)."""
    return f'{prefix}-{os.getpid()}-{next(_channels)}-{time.monotonic_ns()}'


@dataclasses.dataclass(frozen=True)
class EmulatorConfig:
    """The emulated hardware beyond the driver's configuration.

    Attributes:
        servo_lag_s: first-order lag of the axis behind the CSP demand [s].
        sync_timeout_cycles: SYNC periods without a SYNC after which the drive faults.
        record_targets: SYNCs of latched targets to keep for inspection (0: none).
        max_catch_up_s: longest gap the world catches up after; a longer one pauses it [s].
        paddle_start_m: where the paddle starts [m].
        motor_acceleration_factor: the motor's acceleration limit over the driver's a_max.
        motor_velocity_factor: the motor's velocity limit over the driver's v_max.

    """

    servo_lag_s: float = 0.0005
    sync_timeout_cycles: int = 10
    record_targets: int = 0
    max_catch_up_s: float = 2.0
    paddle_start_m: float = 0.10
    motor_acceleration_factor: float = 5.0
    motor_velocity_factor: float = 1.2

    def motor_limits(self, limits: PaddleLimits) -> PaddleLimits:
        """Return the motor's limits: the driver's stroke, more speed and acceleration."""
        return dataclasses.replace(limits, v_max=limits.v_max * self.motor_velocity_factor,
                                   a_max=limits.a_max * self.motor_acceleration_factor)


class Emulator:
    """The emulated drive and encoder on a virtual (or any python-can) bus, coupled to a world.

    Args:
        driver_config: the driver's configuration (node ids, EDS files, scaling); the emulator
            emulates the devices the driver expects.
        world: the physics (a `PlantWorld`, a `ClampedWorld`).
        config: the emulated hardware.
        bus_kwargs: python-can bus arguments, e.g. ``{'interface': 'virtual',
            'channel': virtual_channel()}``.

    """

    def __init__(self, driver_config: DriverConfig, world: World,
                 config: EmulatorConfig | None = None, *, bus_kwargs: dict[str, Any]) -> None:
        self.config = config = EmulatorConfig() if config is None else config
        self.driver_config = driver_config
        self.world = world
        self.period_s = driver_config.period_s
        self._bus_kwargs = dict(bus_kwargs)
        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = 0.05  # a quick disconnect on a quiet bus
        units = Units(driver_config)
        self.axis = EmulatedAxis(config.motor_limits(driver_config.limits), self.period_s,
                                 config.servo_lag_s, config.paddle_start_m)
        self.drive = DriveEmulator(self.network, driver_config.drive_node_id,
                                   str(driver_config.drive_eds), units, self.axis,
                                   sync_timeout_cycles=config.sync_timeout_cycles,
                                   bridging_cycles=driver_config.csp_bridging_cycles,
                                   record_targets=config.record_targets)
        self.encoder: EncoderEmulator | None = None
        if driver_config.encoder_source is EncoderSource.CANOPEN_ENCODER:
            self.encoder = EncoderEmulator(self.network, driver_config.encoder_node_id,
                                           str(driver_config.encoder_eds), units)
        self.network.subscribe(NMT_COB_ID, self._on_nmt)
        self.network.subscribe(SYNC_COB_ID, self._on_sync)
        self._lock = threading.Lock()
        self._grid = SyncGrid(self.period_s)
        self._step = 0
        self._max_catch_up = max(1, round(config.max_catch_up_s / self.period_s))
        self.sync_count = 0
        self.late_answers_dropped = 0
        self._answer_window_s = driver_config.answer_fraction * self.period_s
        self.errors = 0
        self.last_error = ''
        self.world_offset_s = math.nan  # wall clock minus world time, set at the first SYNC
        self._connected = False
        self._ball_due: tuple[float, float, int, float, float] | None = None

    # ---- lifetime

    def connect(self) -> Emulator:
        """Connect to the bus and power the devices on (they send their boot-up)."""
        self.network.connect(**self._bus_kwargs)
        self._connected = True
        self.drive.power_on()
        if self.encoder is not None:
            self.encoder.boot()
        return self

    def disconnect(self) -> None:
        """Leave the bus (idempotent)."""
        if self._connected:
            self._connected = False
            self.network.disconnect()

    def __enter__(self) -> Emulator:
        """Connect."""
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        """Disconnect."""
        self.disconnect()

    # ---- fault injection and inspection (any thread)

    def inject(self, kind: FaultKind) -> None:
        """Inject a fault (see `FaultKind`)."""
        with self._lock:
            if kind is FaultKind.ENCODER_SILENT:
                if self.encoder is None:
                    self.drive.inject(FaultKind.DRIVE_SILENT)
                else:
                    self.encoder.silent = True
            else:
                self.drive.inject(kind)

    def clear(self, kind: FaultKind) -> None:
        """End a lasting injected fault."""
        with self._lock:
            if kind is FaultKind.ENCODER_SILENT and self.encoder is not None:
                self.encoder.silent = False
            else:
                self.drive.clear(kind)

    def records(self) -> list[TargetRecord]:
        """Return the targets the drive latched, oldest first (EmulatorConfig.record_targets)."""
        with self._lock:
            return list(self.drive.records)

    @contextlib.contextmanager
    def locked(self) -> Iterator[None]:
        """Hold the SYNC handling while the caller reads or changes several things at once."""
        with self._lock:
            yield

    def snapshot(self) -> dict[str, Any]:
        """Return the emulated hardware's state (plain values)."""
        with self._lock:
            return {
                'drive_state': self.drive.state.value,
                'error_code': self.drive.error_code,
                'axis_z': self.axis.z,
                'axis_v': self.axis.v,
                'world_t': self.world.t,
                'angle_rad': self.world.pendulum_angle(),
                'syncs': self.sync_count,
                'late_answers_dropped': self.late_answers_dropped,
                'errors': self.errors,
                'last_error': self.last_error,
                'injected': list(self.drive.injected),
            }

    def ball(self) -> BallSnapshot | None:
        """Return the world's ball, if any."""
        with self._lock:
            return self.world.ball()

    def schedule_ball(self, impact_time_s: float, side: int, amplitude_rad: float,
                      flight_time_s: float) -> tuple[bool, str]:
        """Drop a ball in for the nominal impact at impact_time_s [s, wall clock].

        As the simulator does: the ball appears on its nominal flight 0.1 s after it would
        have left the previous impact, i.e. at impact - flight + 0.1.
        """
        if not hasattr(self.world, 'launch_ball'):
            return False, f'the {type(self.world).__name__} has no ball'
        with self._lock:
            self._ball_due = (impact_time_s - flight_time_s + 0.1, impact_time_s, side,
                              amplitude_rad, flight_time_s)
        return True, f'ball for the impact at {impact_time_s:.3f} s'

    # ---- network hooks (notifier thread; guarded)

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        try:
            command, node_id = int(data[0]), int(data[1])
            devices = [self.drive] if self.encoder is None else [self.drive, self.encoder]
            for device in devices:
                if node_id in (0, device.node_id):
                    device.on_nmt(command)
        except Exception as err:  # canopen would drop this callback for good
            self._failed('NMT', err)

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        try:
            # The bus time stamp (python-can: wall clock at sending or at reception by the
            # kernel) places the SYNC on the world's grid: a late notifier thread does not.
            self._sync(timestamp if timestamp > 0.0 else time.time())
        except Exception as err:
            self._failed('SYNC', err)

    def _failed(self, what: str, err: BaseException) -> None:
        self.errors += 1
        self.last_error = f'{what}: {err!r}'
        logger.exception('emulator: %s handling failed', what)

    def _sync(self, now: float) -> None:
        grid = self._grid
        with self._lock:
            self.sync_count += 1
            if not grid.started:
                grid.restart(now, self._step)
                slot = self._step
            else:
                slot = grid.place(now)
            behind = slot - self._step
            if behind > self._max_catch_up:
                # A long pause (no SYNC): the world waited; restart the grid here.
                grid.restart(now, self._step)
                slot, behind = self._step, 0
            self.world_offset_s = grid.time_of(self._step) - self.world.t
            drive = self.drive
            if behind > 0:
                self.world.advance([drive.move(grid.time_of(self._step + 1 + i))
                                    for i in range(behind)])
                self._step += behind
            # The devices latch their positions when the SYNC arrives, which is up to a period
            # after the start of its slot (the world's time now).
            slot_start = grid.time_of(slot)
            latch_s = min(max(now - slot_start, 0.0), self.period_s)
            # A real drive answers within microseconds. An emulator that gets here after the
            # master has given up waiting (its deadline, the slot's start, + 0.8 T) stays silent
            # for this SYNC: an answer sent now could be taken for the next SYNC's.
            answer = time.time() < slot_start + self._answer_window_s
            if not answer:
                self.late_answers_dropped += 1
            angle = self.world.pendulum_angle(latch_s)
            drive.latch_delay_s = latch_s
            drive.aux_angle_rad = angle
            encoder = self.encoder
            if encoder is not None:
                encoder.angle_rad = angle
                encoder.send_tpdos(answer)
                encoder.apply_pending()
            if drive.on_sync(self._step, slot_start, answer):
                drive.record(now)
        if answer:
            # The answers are on the bus: let the driver's threads take the GIL before the
            # world's step, which the real drive would not make them wait for. (Behind, the
            # emulator catches up at full speed instead.)
            time.sleep(_YIELD_S)
        with self._lock:
            self.world.advance([drive.move(grid.time_of(self._step + 1))])
            self._step += 1
            due_ball = self._ball_due
            if due_ball is not None and now >= due_ball[0]:
                self._ball_due = None
                _, impact, side, amplitude, flight = due_ball
                world_impact = impact - self.world_offset_s
                if world_impact > self.world.t:
                    self.world.launch_ball(world_impact, side, amplitude,  # type: ignore[attr-defined]
                                           flight)
