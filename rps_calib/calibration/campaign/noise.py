"""Measurement-noise models for the operator's table alignment (mm).

The paper's noise is the operator's error when jogging the table until the
mark lies under the probe ball: one independent draw per table axis (x, y)
of every ``pose`` record. Models are written ``gauss:SIGMA`` (normal, standard
deviation SIGMA mm), ``uniform:A`` (uniform in [-A, A] mm) or ``none``.
"""
from dataclasses import dataclass
import math

import numpy as np

NOISE_KINDS = ('gauss', 'uniform', 'none')
#: Largest scale of a noise model, mm: an operator who misses the mark by more than this
#: (two thirds of the default table travel) is not aligning at all.
SCALE_MAX = 100.0


@dataclass(frozen=True)
class NoiseModel:
    """Per-axis table-alignment noise.

    Attributes
    ----------
    kind : str
        ``'gauss'``, ``'uniform'`` or ``'none'``.
    scale : float
        Standard deviation (gauss) or half-width (uniform), mm; 0 for none.
    """

    kind: str = 'none'
    scale: float = 0.0

    def __post_init__(self):
        if self.kind not in NOISE_KINDS:
            raise ValueError(f'noise: kind {self.kind!r} is not one of {NOISE_KINDS}')
        if not math.isfinite(self.scale) or self.scale < 0.0:
            raise ValueError(f'noise: scale {self.scale} mm must be finite and >= 0')
        if self.scale > SCALE_MAX:
            raise ValueError(f'noise: scale {self.scale:.6g} mm is outside the bound '
                             f'[0, {SCALE_MAX:g}] mm')
        if self.kind == 'none' and self.scale != 0.0:
            raise ValueError('noise: kind none takes no scale')

    @classmethod
    def parse(cls, text):
        """Parse ``gauss:SIGMA``, ``uniform:A`` or ``none`` (mm).

        Examples
        --------
        >>> NoiseModel.parse('gauss:0.2')
        NoiseModel(kind='gauss', scale=0.2)
        """
        text = str(text).strip().lower()
        if text in ('none', '0'):
            return cls()
        kind, sep, value = text.partition(':')
        if not sep or kind not in ('gauss', 'uniform'):
            raise ValueError(f'noise: {text!r} is not gauss:SIGMA, uniform:A or none')
        try:
            scale = float(value)
        except ValueError:
            raise ValueError(f'noise: scale {value!r} in {text!r} is not a number') from None
        return cls(kind, scale)

    def __str__(self):
        return 'none' if self.kind == 'none' else f'{self.kind}:{self.scale:g}'

    @property
    def std(self):
        """Standard deviation per axis, mm."""
        if self.kind == 'uniform':
            return self.scale / math.sqrt(3.0)
        return self.scale

    def sample(self, rng, shape):
        """Draw noise of the given shape, mm, from ``rng`` (numpy Generator)."""
        if self.kind == 'gauss':
            return rng.normal(0.0, self.scale, size=shape)
        if self.kind == 'uniform':
            return rng.uniform(-self.scale, self.scale, size=shape)
        return np.zeros(shape)
