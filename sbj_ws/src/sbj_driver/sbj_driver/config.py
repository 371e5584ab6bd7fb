"""The driver's settings: one frozen dataclass, checked once, with the shipped EDS files.

Pure: no rclpy (the node reads its parameters into a `DriverConfig`), no canopen.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import os
from pathlib import Path

from sbj_model.limits import PaddleLimits

from sbj_driver.errors import DriverConfigError

__all__ = [
    'AUX_POSITION_INDEX',
    'EDS_DRIVE',
    'EDS_ENCODER',
    'PACKAGE_NAME',
    'CanConfig',
    'DriverConfig',
    'EncoderSource',
    'eds_path',
]

PACKAGE_NAME = 'sbj_driver'
EDS_DRIVE = 'sbj_drive.eds'
EDS_ENCODER = 'sbj_encoder.eds'
AUX_POSITION_INDEX = 0x20A0
"""Default object of the drive's auxiliary encoder input (manufacturer specific)."""


class EncoderSource(enum.Enum):
    """Where the pendulum angle comes from."""

    CANOPEN_ENCODER = 'canopen_encoder'
    """A CiA 406 encoder node: position value 0x6004, its own TPDO."""
    DRIVE_AUX = 'drive_aux'
    """The drive's auxiliary encoder input, in a second TPDO of the drive."""

    @classmethod
    def parse(cls, text: str) -> EncoderSource:
        """Return the source named by text, or raise with the valid names."""
        try:
            return cls(text)
        except ValueError:
            names = ', '.join(repr(s.value) for s in cls)
            raise DriverConfigError(f'encoder_source={text!r} is unknown; choose {names}'
                                    ) from None


def eds_path(name: str) -> Path:
    """Return the path of a shipped EDS file: the installed share folder, else the source tree."""
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:
        pass
    else:
        try:
            installed = Path(get_package_share_directory(PACKAGE_NAME)) / 'eds' / name
        except (PackageNotFoundError, ValueError):
            pass
        else:
            if installed.is_file():
                return installed
    source = Path(__file__).resolve().parent.parent / 'eds' / name
    if source.is_file():
        return source
    raise DriverConfigError(f'the EDS file {name} was found neither in the share folder of '
                            f"'{PACKAGE_NAME}' nor at {source}; rebuild the workspace "
                            '(make setup) or pass eds_drive / eds_encoder')


@dataclasses.dataclass(frozen=True)
class CanConfig:
    """The python-can bus: interface, channel and bitrate (ignored by socketcan and virtual)."""

    interface: str = 'socketcan'
    channel: str = 'can0'
    bitrate: int = 1_000_000

    def bus_kwargs(self) -> dict[str, object]:
        """Return the keyword arguments of `can.Bus` / `canopen.Network.connect`."""
        kwargs: dict[str, object] = {'interface': self.interface, 'channel': self.channel}
        if self.interface not in ('socketcan', 'virtual'):
            kwargs['bitrate'] = self.bitrate
        return kwargs


def _check_int(name: str, value: int, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise DriverConfigError(f'{name}={value!r} must be an integer in [{low}, {high}]')


@dataclasses.dataclass(frozen=True)
class DriverConfig:
    """Everything the CAN side needs; units in the names, SI otherwise.

    Attributes:
        can: the bus.
        limits: stroke [m], v_max [m/s], a_max [m/s^2] of the paddle (the model parameters).
        cycle_rate_hz: SYNC rate [Hz].
        publish_rate_hz: rate of the joint states handed to the node [Hz], decimated from the
            cycle.
        drive_node_id, encoder_node_id: CANopen node ids (1..127).
        encoder_source: where the pendulum angle comes from.
        encoder_counts_per_rev: pendulum encoder resolution; a single-turn reading wraps here.
        encoder_zero_offset_counts: the reading at phi = 0 (hanging).
        paddle_counts_per_meter: drive position units per metre of paddle travel.
        paddle_zero_offset_counts: the drive position at z_p = 0.
        drive_aux_object: object index of the drive's auxiliary encoder position.
        eds_drive, eds_encoder: EDS files of the drive and the encoder.
        watchdog_silent_cycles: cycles without the drive's (or encoder's) TPDO before the driver
            quick-stops and faults.
        csp_lead_cycles: how many cycles after its SYNC a target position is reached (the
            drive's CSP delay; 1 for linear interpolation over one cycle).
        csp_bridging_cycles: how many periods without a SYNC the drive continues its demand at
            its last velocity before it holds it (its "missing setpoint" behaviour; 0: holds at
            once). After skipped SYNCs the limiter continues from the demand so bridged.
        velocity_window: samples of the pendulum velocity fit (sbj_model VelocityEstimator).
        paddle_velocity_window: samples of the paddle velocity fit.
        answer_fraction: part of the period the cycle waits for the TPDOs of its SYNC.
        late_fraction: a SYNC sent later than this part of the period counts as late.
        bringup_timeout_s: longest wait for a boot-up or a state change [s].
        stop_timeout_s: longest braking and disabling on shutdown [s].

    """

    can: CanConfig = dataclasses.field(default_factory=CanConfig)
    limits: PaddleLimits = dataclasses.field(default_factory=PaddleLimits)
    cycle_rate_hz: int = 1000
    publish_rate_hz: float = 200.0
    drive_node_id: int = 1
    encoder_node_id: int = 2
    encoder_source: EncoderSource = EncoderSource.CANOPEN_ENCODER
    encoder_counts_per_rev: int = 2**16
    encoder_zero_offset_counts: int = 0
    paddle_counts_per_meter: int = 1_000_000
    paddle_zero_offset_counts: int = 0
    drive_aux_object: int = AUX_POSITION_INDEX
    eds_drive: str = ''
    eds_encoder: str = ''
    watchdog_silent_cycles: int = 20
    csp_lead_cycles: int = 1
    csp_bridging_cycles: int = 10
    velocity_window: int = 40
    paddle_velocity_window: int = 10
    answer_fraction: float = 0.8
    late_fraction: float = 0.25
    bringup_timeout_s: float = 1.0
    stop_timeout_s: float = 1.0

    def __post_init__(self) -> None:
        _check_int('cycle_rate_hz', self.cycle_rate_hz, 100, 2000)
        if not (math.isfinite(self.publish_rate_hz)
                and 1.0 <= self.publish_rate_hz <= self.cycle_rate_hz):
            raise DriverConfigError(f'publish_rate_hz={self.publish_rate_hz} must lie in '
                                    f'[1, cycle_rate_hz={self.cycle_rate_hz}] Hz')
        _check_int('drive_node_id', self.drive_node_id, 1, 127)
        _check_int('encoder_node_id', self.encoder_node_id, 1, 127)
        if (self.encoder_source is EncoderSource.CANOPEN_ENCODER
                and self.encoder_node_id == self.drive_node_id):
            raise DriverConfigError(f'encoder_node_id={self.encoder_node_id} equals '
                                    'drive_node_id: give each node its own id')
        _check_int('encoder_counts_per_rev', self.encoder_counts_per_rev, 4, 2**31)
        _check_int('encoder_zero_offset_counts', self.encoder_zero_offset_counts,
                   -(2**31), 2**32 - 1)
        _check_int('paddle_counts_per_meter', self.paddle_counts_per_meter, 1, 10**9)
        _check_int('paddle_zero_offset_counts', self.paddle_zero_offset_counts,
                   -(2**31), 2**31 - 1)
        _check_int('drive_aux_object', self.drive_aux_object, 0x2000, 0x5FFF)
        _check_int('watchdog_silent_cycles', self.watchdog_silent_cycles, 1, 1000)
        _check_int('csp_lead_cycles', self.csp_lead_cycles, 0, 10)
        _check_int('csp_bridging_cycles', self.csp_bridging_cycles, 0, 1000)
        _check_int('velocity_window', self.velocity_window, 3, 1000)
        _check_int('paddle_velocity_window', self.paddle_velocity_window, 3, 1000)
        for name, low, high in (('answer_fraction', 0.1, 0.95), ('late_fraction', 0.01, 0.9),
                                ('bringup_timeout_s', 0.05, 60.0),
                                ('stop_timeout_s', 0.05, 60.0)):
            value = getattr(self, name)
            if not (math.isfinite(value) and low <= value <= high):
                raise DriverConfigError(f'{name}={value} must lie in [{low}, {high}]')
        top = self.paddle_zero_offset_counts + self.limits.z_max * self.paddle_counts_per_meter
        bottom = self.paddle_zero_offset_counts + self.limits.z_min * self.paddle_counts_per_meter
        if not -(2**31) <= bottom <= top < 2**31:
            raise DriverConfigError(f'the stroke [{self.limits.z_min}, {self.limits.z_max}] m is '
                                    f'{bottom:.0f} .. {top:.0f} counts, outside a 32-bit target '
                                    'position: lower paddle_counts_per_meter or the offset')
        for name in ('eds_drive', 'eds_encoder'):
            path = getattr(self, name)
            if path and not os.path.isfile(path):
                raise DriverConfigError(f'{name}={path!r} is not a file; give the path of the '
                                        "device's EDS, or '' for the shipped one")

    @property
    def period_s(self) -> float:
        """Return the SYNC period [s]."""
        return 1.0 / self.cycle_rate_hz

    @property
    def publish_every(self) -> int:
        """Return the cycles per published joint state."""
        return max(1, round(self.cycle_rate_hz / self.publish_rate_hz))

    @property
    def drive_eds(self) -> Path:
        """Return the drive's EDS file (the shipped one unless given)."""
        return Path(self.eds_drive) if self.eds_drive else eds_path(EDS_DRIVE)

    @property
    def encoder_eds(self) -> Path:
        """Return the encoder's EDS file (the shipped one unless given)."""
        return Path(self.eds_encoder) if self.eds_encoder else eds_path(EDS_ENCODER)
