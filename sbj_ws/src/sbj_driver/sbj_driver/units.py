"""Counts to SI units and back, with sbj_model's encoder models (the simulator's sensors).

The drive reports the paddle in its position units (`LinearEncoderModel`: counts per metre and
the count at z_p = 0); the pendulum encoder is single-turn (`EncoderModel`: counts per
revolution and the count at phi = 0), so its reading wraps once a turn and is unwrapped here to
the half turn around the zero.
"""

from __future__ import annotations

from sbj_model.encoder import EncoderModel, LinearEncoderModel

from sbj_driver.config import DriverConfig

__all__ = ['Units']


class Units:
    """Conversions of one configuration (built once: the models are checked on construction)."""

    def __init__(self, config: DriverConfig) -> None:
        self.paddle = LinearEncoderModel(config.paddle_counts_per_meter,
                                         config.paddle_zero_offset_counts)
        self.encoder = EncoderModel(config.encoder_counts_per_rev, 0)
        self.counts_per_rev = config.encoder_counts_per_rev
        self.zero_offset_counts = config.encoder_zero_offset_counts

    def paddle_of(self, counts: int) -> float:
        """Return the paddle position [m] of a drive position [counts]."""
        return self.paddle.counts_to_position(counts)

    def counts_of(self, z_p: float) -> int:
        """Return the drive position [counts] of a paddle position [m] (nearest count)."""
        return self.paddle.position_to_counts(z_p)

    def angle_of(self, counts: int) -> float:
        """Return the pendulum angle [rad] in [-pi, pi) of a single-turn encoder reading."""
        cpr = self.counts_per_rev
        delta = (counts - self.zero_offset_counts) % cpr
        if delta >= cpr // 2:
            delta -= cpr
        return self.encoder.counts_to_angle(delta)

    def encoder_counts_of(self, phi: float) -> int:
        """Return the single-turn reading [0, counts_per_rev) at the angle [rad]."""
        return (self.encoder.angle_to_counts(phi) + self.zero_offset_counts) % self.counts_per_rev
