"""Everything on the CAN side of the driver in one object: bus, controller, cycle, emulator.

`DriverRuntime` is what runs in the CAN cycle's process (sbj_driver.host.ProcessHost) or, with
the thread host, in the ROS process. It opens the bus (with ``emulate`` a private virtual bus
and the emulator on it), starts the cycle, brings the drive up and on `stop` brakes the axis,
disables the drive and closes everything. Pure: no rclpy.
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
import logging
import math
import threading
import time
from typing import Any

import canopen
from sbj_model import juggling_constants, load_params
from sbj_model.trajectory import PaddleTrajectory, TrajectoryError

from sbj_driver.config import CanConfig, DriverConfig
from sbj_driver.controller import DriveController, EventSink, FinalReport, SampleSink
from sbj_driver.cycle import CanCycle, TimingSummary, run_with_priority
from sbj_driver.errors import BringUpError, DriverConfigError

__all__ = ['BallSink', 'DriverRuntime', 'DriverStatus', 'EmulationSettings']

logger = logging.getLogger(__name__)

BallSink = Callable[[Any], None]
"""Receives the emulated ball (`sbj_driver.emulator.BallSnapshot`, wall-clock time)."""


@dataclasses.dataclass(frozen=True)
class EmulationSettings:
    """How to emulate the hardware (``emulate:=true``).

    Attributes:
        world: 'plant' (the sbj_sim plant swings the pendulum) or 'clamped' (the pendulum is
            held at start_amplitude_deg; no sbj_sim needed).
        start_amplitude_deg: the pendulum is released at rest at +amplitude [deg].
        params_file: the emulated robot's parameter file ('' the driver's model parameters).
        servo_lag_s: the axis' lag behind the CSP demand [s].
        record_targets: SYNCs of latched targets the emulator keeps (tests).
        channel: the virtual bus channel ('' a unique one).

    """

    world: str = 'plant'
    start_amplitude_deg: float = 20.0
    params_file: str = ''
    servo_lag_s: float = 0.0005
    record_targets: int = 0
    channel: str = ''

    def __post_init__(self) -> None:
        if self.world not in ('plant', 'clamped'):
            raise DriverConfigError(f"emulation world {self.world!r} is unknown; choose 'plant' "
                                    "or 'clamped'")
        if not (math.isfinite(self.start_amplitude_deg)
                and -90.0 < self.start_amplitude_deg < 90.0):
            raise DriverConfigError(f'emulator_start_amplitude_deg={self.start_amplitude_deg} '
                                    'must lie in (-90, 90) deg')


@dataclasses.dataclass(frozen=True)
class DriverStatus:
    """A snapshot for diagnostics: controller, cycle timing of the last window, emulator."""

    controller: dict[str, Any]
    timing: TimingSummary
    totals: dict[str, int]
    emulator: dict[str, Any] | None
    host: str


class DriverRuntime:
    """The CAN side: open the bus, run the cycle, bring up, take commands, stop.

    Args:
        config: the driver settings.
        emulation: None for hardware; settings to run against the built-in emulator.
        on_sample: receives the decimated joint samples (cycle thread).
        on_event: receives (level, message) events.
        on_ball: receives the emulated ball at the sample rate (emulation with a ball only).
        keep_all: keep every cycle's timing (benchmarks).
        cycle_priority: SCHED_FIFO priority of the bus threads and the cycle (0: normal).

    """

    def __init__(self, config: DriverConfig, emulation: EmulationSettings | None = None, *,
                 on_sample: SampleSink | None = None, on_event: EventSink | None = None,
                 on_ball: BallSink | None = None, keep_all: bool = False,
                 cycle_priority: int = 0) -> None:
        self.config = config
        self.emulation = emulation
        self._on_sample = on_sample
        self._on_event = on_event
        self._on_ball = on_ball
        self._keep_all = keep_all
        self._priority = cycle_priority
        self.network: canopen.Network | None = None
        self.controller: DriveController | None = None
        self.cycle: CanCycle | None = None
        self.emulator: Any = None
        self._stopped = threading.Event()
        self._ball_every = 0

    # ---- lifetime

    def start(self) -> None:
        """Open the bus, start the cycle and bring the drive up.

        Raises:
            BringUpError: the bus cannot be opened or the bring-up failed (the runtime is
                closed again).
            DriverConfigError: a setting is unusable.

        """
        config = self.config
        try:
            if self.emulation is not None:
                config = self._start_emulator(config)
            network = canopen.Network()
            network.NOTIFIER_CYCLE = 0.05  # disconnect() returns quickly on a quiet bus
            self.network = network
            self.controller = DriveController(network, config, on_sample=self._sample,
                                              on_event=self._on_event)
            self.cycle = CanCycle(network.sync, self.controller, config.cycle_rate_hz,
                                  lead_cycles=config.csp_lead_cycles,
                                  answer_fraction=config.answer_fraction,
                                  late_fraction=config.late_fraction, keep_all=self._keep_all)
            # The bus threads and the cycle inherit the priority; this thread keeps its own.
            run_with_priority(self._priority, lambda: self._start_threads(config))
            self.controller.bring_up()
        except BaseException:
            self._close()
            raise

    def _start_threads(self, config: DriverConfig) -> None:
        assert self.network is not None and self.cycle is not None
        if self.emulator is not None:
            self.emulator.connect()
        try:
            self.network.connect(**config.can.bus_kwargs())
        except (OSError, ValueError, ImportError) as err:
            raise BringUpError(f'cannot open the CAN bus (interface {config.can.interface!r}, '
                               f'channel {config.can.channel!r}): {err}; check can_interface / '
                               'can_channel and that the interface is up (ip link set can0 up '
                               'type can bitrate 1000000)') from err
        self.cycle.start()

    def _start_emulator(self, config: DriverConfig) -> DriverConfig:
        from sbj_driver.emulator import ClampedWorld, Emulator, EmulatorConfig, virtual_channel

        settings = self.emulation
        assert settings is not None
        channel = settings.channel or virtual_channel('sbj-emulate')
        config = dataclasses.replace(config, can=CanConfig('virtual', channel))
        self.config = config
        amplitude = math.radians(settings.start_amplitude_deg)
        params = load_params(settings.params_file or None)
        # Where the simulator starts it: after the left strike of the 20 deg cycle.
        hold = float(juggling_constants(params, math.radians(20.0)).state_after_left_strike[2])
        paddle = min(max(hold, config.limits.z_min), config.limits.z_max)
        emulator_config = EmulatorConfig(servo_lag_s=settings.servo_lag_s,
                                         record_targets=settings.record_targets,
                                         paddle_start_m=paddle)
        world: Any
        if settings.world == 'plant':
            from sbj_driver.emulator.plant_world import PlantWorld

            motor = emulator_config.motor_limits(config.limits)
            # The plant's own paddle limiter must pass the motor's motion unchanged.
            plant_params = dataclasses.replace(params, v_max=max(params.v_max, motor.v_max),
                                               u_max=max(params.u_max, motor.a_max))
            world = PlantWorld(plant_params, config.period_s, start_amplitude_rad=amplitude,
                               paddle_m=paddle, t0=time.time())
        else:
            world = ClampedWorld(config.period_s, amplitude, time.time())
        self.emulator = Emulator(config, world, emulator_config,
                                 bus_kwargs={'interface': 'virtual', 'channel': channel})
        return config

    def _sample(self, sample: Any) -> None:
        if self._on_sample is not None:
            self._on_sample(sample)
        emulator = self.emulator
        if self._on_ball is not None and emulator is not None:
            ball = emulator.world.ball()  # read in the cycle thread: a frozen snapshot
            if ball is not None:
                offset = emulator.world_offset_s
                self._on_ball(dataclasses.replace(ball, t=ball.t + offset))

    def stop(self, timeout_s: float | None = None) -> FinalReport:
        """Brake the axis to rest, disable the drive, close the bus; return how it ended."""
        controller = self.controller
        try:
            if controller is None:
                return FinalReport(False, math.nan, math.nan, 0.0, math.nan, 'UNKNOWN', 'idle',
                                   'the driver was never started')
            return controller.stop(timeout_s)
        finally:
            self._close()

    def _close(self) -> None:
        if self._stopped.is_set():
            return
        self._stopped.set()
        if self.cycle is not None:
            try:
                self.cycle.stop()
            except Exception as err:  # closing must go on
                logger.error('sbj_driver: stopping the cycle: %s', err)
        for closer in (self.network, self.emulator):
            if closer is not None:
                try:
                    closer.disconnect()
                except Exception as err:
                    logger.error('sbj_driver: disconnecting: %s', err)

    # ---- commands

    def submit_trajectory(self, start_s: float, t: list[float], z: list[float],
                          v: list[float]) -> str | None:
        """Queue a paddle trajectory (knots relative to start_s); return why refused, or None.

        Every refusal is counted once, in the controller's counters (the diagnostics' count).
        """
        controller = self.controller
        if controller is None:
            return 'trajectory refused: the driver is not started'
        try:
            trajectory = PaddleTrajectory.from_points(start_s, t, z, v)
        except TrajectoryError as err:
            reason = f'trajectory rejected: {err}'
            controller.record_rejection(reason)
            return reason
        return controller.accept_trajectory(trajectory)

    def reset_fault(self) -> tuple[bool, str]:
        """Leave FAULT; return (success, message)."""
        if self.controller is None:
            return False, 'the driver is not started'
        return self.controller.reset_fault()

    def inject_fault(self, kind: str, clear: bool = False) -> tuple[bool, str]:
        """Inject (or clear) an emulator fault by name; only with emulation."""
        if self.emulator is None:
            return False, 'fault injection needs emulate:=true'
        from sbj_driver.emulator import FaultKind

        try:
            fault = FaultKind(kind)
        except ValueError:
            names = ', '.join(f.value for f in FaultKind)
            return False, f'unknown fault {kind!r}; choose one of {names}'
        if clear:
            self.emulator.clear(fault)
            return True, f'cleared {fault.value}'
        self.emulator.inject(fault)
        return True, f'injected {fault.value}'

    def launch_ball(self, impact_time_s: float, side: int, amplitude_rad: float,
                    flight_time_s: float) -> tuple[bool, str]:
        """Drop an emulated ball in for a nominal impact (wall clock); only with emulation."""
        if self.emulator is None:
            return False, 'a ball needs emulate:=true'
        result: tuple[bool, str] = self.emulator.schedule_ball(impact_time_s, side,
                                                               amplitude_rad, flight_time_s)
        return result

    def sample_after(self, time_s: float) -> None:
        """Publish the first sample at or after time_s (a nominal impact) as well."""
        if self.controller is not None:
            self.controller.sample_after(time_s)

    def set_publish_rate(self, rate_hz: float) -> int:
        """Set the sample rate [Hz]; return the cycles per sample."""
        if self.controller is None:
            raise BringUpError('the driver is not started')
        return self.controller.set_publish_rate(rate_hz)

    def status(self, host: str = 'thread') -> DriverStatus:
        """Return the diagnostics snapshot and start a new timing window."""
        controller = self.controller
        cycle = self.cycle
        if controller is None or cycle is None:
            raise BringUpError('the driver is not started')
        stats = cycle.stats
        totals = {'cycles': stats.total_cycles, 'late_cycles': stats.total_late,
                  'missed_syncs': stats.missed_total, 'unanswered': stats.total_unanswered}
        emulator = None if self.emulator is None else self.emulator.snapshot()
        return DriverStatus(controller.status(), stats.take_window(), totals, emulator, host)
