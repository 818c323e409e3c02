"""Taxel conditioning: raw ADC counts -> zeroed, normalised contact readings in [0, 1].

One definition, used by the simulator (:func:`gripstate.sim.sensors.taxel_readings`) and the
taxel board reader (:class:`gripstate.hardware.taxels.TaxelBoard`), so training data and live
data are conditioned alike (a test feeds both the same raw stream). The seed paper says only
"zeroed at the beginning of each grasp and normalised between 0 and 1"; gripstate's rule, per
sensor, is::

    zero = mean of the last ZERO_SAMPLES raw samples up to and including the grasp's first
    c    = clip((raw - zero) / max(adc_max - zero, MIN_SPAN_COUNTS), 0, 1)

* **zeroing window**: averaging :data:`ZERO_SAMPLES` (5, 0.1 s at 50 Hz) samples of the
  unloaded taxel keeps one noisy sample from shifting the whole grasp;
* **span guard**: a taxel zeroed at (or next to) the ADC rail cannot rise further; the span is
  at least :data:`MIN_SPAN_COUNTS` so the division never blows up (it reads 0 or 1, never
  NaN or infinity);
* **clip**: readings below the zero are 0, at the rail 1.

A neutral module (numpy only): both hardware/ and sim/ import it, and it imports neither.
"""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = [
    "ADC_MAX_10BIT",
    "ZERO_SAMPLES",
    "MIN_SPAN_COUNTS",
    "condition",
    "condition_grasp",
    "TaxelConditioner",
]

ADC_MAX_10BIT = 1023  # full-scale count of the 10-bit ADC (seed paper, section III-B)
ZERO_SAMPLES = 5  # samples averaged into a grasp's zero
MIN_SPAN_COUNTS = 1.0  # smallest divisor, ADC counts


def condition(raw: np.ndarray, zero: np.ndarray, adc_max: float = ADC_MAX_10BIT) -> np.ndarray:
    """Zeroed, normalised readings ``clip((raw - zero) / max(adc_max - zero, 1), 0, 1)``.

    Args:
        raw: ADC counts, any shape (e.g. ``(T, F, S)`` or ``(F, S)``).
        zero: the grasp's zero, counts, broadcastable to ``raw`` (e.g. ``(F, S)``).
        adc_max: full-scale count (1023 for 10 bits).
    Returns:
        readings in [0, 1], float64, the shape of ``raw``.
    """
    raw = np.asarray(raw, dtype=np.float64)
    zero = np.asarray(zero, dtype=np.float64)
    span = np.maximum(adc_max - zero, MIN_SPAN_COUNTS)
    return np.clip((raw - zero) / span, 0.0, 1.0)


def condition_grasp(
    adc: np.ndarray,
    preroll: int = 0,
    adc_max: float = ADC_MAX_10BIT,
    zero_samples: int = ZERO_SAMPLES,
) -> np.ndarray:
    """Condition one grasp's raw stream at once (the simulator's form).

    Args:
        adc: ``(P + T, ...)`` counts: ``preroll`` = P samples taken before the grasp (the hand
            at rest), then the grasp's T samples; row P is the grasp's first sample.
        preroll: P, how many leading rows come before the grasp.
        adc_max: full-scale count.
        zero_samples: the zeroing window (the last samples up to and including row P).
    Returns:
        ``(T, ...)`` readings of the grasp's rows, as :class:`TaxelConditioner` gives them.
    """
    adc = np.asarray(adc, dtype=np.float64)
    if not 0 <= preroll < adc.shape[0]:
        raise ValueError(f"preroll {preroll}: expected 0 <= preroll < {adc.shape[0]} rows")
    if zero_samples < 1:
        raise ValueError(f"zero_samples {zero_samples}: expected at least 1")
    window = adc[max(0, preroll + 1 - zero_samples) : preroll + 1]
    return condition(adc[preroll:], window.mean(axis=0), adc_max)


class TaxelConditioner:
    """The streaming form of :func:`condition_grasp` (the hardware reader's).

    ``observe(raw)`` every sample as it arrives; ``zero()`` at a grasp's first sample (after
    observing it); ``condition(raw)`` gives the reading.

    Args:
        shape: shape of one sample, e.g. ``(F, S)``.
        adc_max: full-scale count.
        zero_samples: the zeroing window.
    """

    def __init__(
        self,
        shape: tuple[int, ...],
        adc_max: float = ADC_MAX_10BIT,
        zero_samples: int = ZERO_SAMPLES,
    ) -> None:
        if zero_samples < 1:
            raise ValueError(f"zero_samples {zero_samples}: expected at least 1")
        self.shape = tuple(shape)
        self.adc_max = adc_max
        self._recent: deque[np.ndarray] = deque(maxlen=zero_samples)
        self._zero = np.zeros(self.shape)
        self._span = np.maximum(adc_max - self._zero, MIN_SPAN_COUNTS)  # condition()'s divisor

    def observe(self, raw: np.ndarray) -> None:
        """Remember one raw sample (counts, ``shape``) for the zeroing window."""
        self._recent.append(np.asarray(raw, dtype=np.float64).reshape(self.shape))

    def zero(self) -> np.ndarray:
        """Take the mean of the last ``zero_samples`` observed samples as the zero."""
        if not self._recent:
            raise ValueError("no sample observed yet: nothing to zero on")
        self._zero = np.mean(np.stack(list(self._recent)), axis=0)
        self._span = np.maximum(self.adc_max - self._zero, MIN_SPAN_COUNTS)
        return self._zero.copy()

    @property
    def zero_counts(self) -> np.ndarray:
        return self._zero.copy()

    def condition(self, raw: np.ndarray) -> np.ndarray:
        """The reading of ``raw`` (counts, ``shape``) against the current zero, [0, 1]:
        :func:`condition`'s arithmetic, its divisor kept from :meth:`zero` (one live sample
        costs a subtraction, a division and a clip)."""
        x = np.subtract(np.reshape(raw, self.shape), self._zero, dtype=np.float64)
        x /= self._span
        return np.clip(x, 0.0, 1.0, out=x)
