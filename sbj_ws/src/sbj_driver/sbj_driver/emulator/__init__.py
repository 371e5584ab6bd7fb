"""The drive emulator for tests and hardware-in-the-loop runs without hardware.

The hardware code path never imports this package; the driver imports it only with
``emulate:=true``. `plant_world` (the sbj_sim plant as the world) is imported on its own, so
the emulator's tests of the axis alone need neither sbj_sim nor CasADi.
"""

from __future__ import annotations

from sbj_driver.emulator.devices import DriveEmulator, EncoderEmulator, FaultKind, TargetRecord
from sbj_driver.emulator.emulator import Emulator, EmulatorConfig, virtual_channel
from sbj_driver.emulator.world import BallSnapshot, ClampedWorld, EmulatedAxis, World

__all__ = [
    'BallSnapshot',
    'ClampedWorld',
    'DriveEmulator',
    'EmulatedAxis',
    'Emulator',
    'EmulatorConfig',
    'EncoderEmulator',
    'FaultKind',
    'TargetRecord',
    'World',
    'virtual_channel',
]
