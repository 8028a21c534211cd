"""Lumped body-frame disturbances ``f(t)`` as sums of sinusoids (paper §6).

A spec per axis (``x``, ``y``, ``w``) is a constant ``offset`` plus terms
``amplitude * sin|cos(frequency_rad_s * t + phase_rad)``, all multiplied by
``scale``. Case 1: ``f_x = 0.08 sin(0.2 t) + 0.04 cos(0.1 t)`` etc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from mwmr_control.validation import ConfigError, require_choice, require_finite, require_range

AXES = ("x", "y", "w")


@dataclass(frozen=True)
class SinusoidTerm:
    """``amplitude * function(frequency_rad_s * t + phase_rad)``."""

    amplitude: float
    frequency_rad_s: float
    function: str = "sin"
    phase_rad: float = 0.0


class SinusoidalDisturbance:
    """Body-frame disturbance ``f(t) = scale * (offset + sum terms)`` (3,) [m/s, m/s, rad/s].

    Parameters
    ----------
    offsets : sequence of 3 float
    terms : sequence of 3 sequences of SinusoidTerm
        Per axis x, y, w.
    scale : float
    """

    def __init__(self, offsets: Sequence[float], terms: Sequence[Sequence[SinusoidTerm]], scale: float = 1.0) -> None:
        self.offsets = np.asarray(offsets, dtype=float)
        self.terms = [list(t) for t in terms]
        self.scale = float(scale)
        # Plain-float tables: the plant calls this 4 times per RK4 sub-step,
        # where numpy's per-call overhead would dominate.
        self._tables = tuple(
            (offset, tuple((t.amplitude, t.frequency_rad_s, t.phase_rad, math.sin if t.function == "sin" else math.cos)
                           for t in axis))
            for offset, axis in zip(self.offsets.tolist(), self.terms)
        )

    def components(self, time_s: float) -> tuple[float, float, float]:
        """``f(t)`` as three floats (fast path for the integrator)."""
        scale = self.scale
        out = []
        for offset, table in self._tables:
            value = offset
            for amplitude, frequency, phase, function in table:
                value += amplitude * function(frequency * time_s + phase)
            out.append(scale * value)
        return out[0], out[1], out[2]

    def __call__(self, time_s: float) -> np.ndarray:
        return np.array(self.components(time_s))

    def scaled(self, scale: float) -> "SinusoidalDisturbance":
        """Same shape, another scale."""
        return SinusoidalDisturbance(self.offsets, self.terms, scale)


def disturbance_from_config(spec: Mapping[str, Any] | None) -> SinusoidalDisturbance:
    """Build a disturbance from a scenario's ``disturbance:`` mapping (``None``: zero)."""
    spec = dict(spec or {})
    offsets, all_terms = [], []
    for axis in AXES:
        axis_spec = spec.get(axis) or {}
        if not isinstance(axis_spec, Mapping):
            raise ConfigError(f"disturbance.{axis} = {axis_spec!r} is invalid: allowed a mapping with offset and terms")
        offsets.append(require_finite(f"disturbance.{axis}.offset", axis_spec.get("offset", 0.0)))
        terms = []
        for j, term in enumerate(axis_spec.get("terms") or []):
            prefix = f"disturbance.{axis}.terms[{j}]"
            terms.append(
                SinusoidTerm(
                    amplitude=require_finite(f"{prefix}.amplitude", term.get("amplitude")),
                    frequency_rad_s=require_range(f"{prefix}.frequency_rad_s", term.get("frequency_rad_s"), 0.0, 1e4),
                    function=require_choice(f"{prefix}.function", term.get("function", "sin"), ("sin", "cos")),
                    phase_rad=require_finite(f"{prefix}.phase_rad", term.get("phase_rad", 0.0)),
                )
            )
        all_terms.append(terms)
    scale = require_finite("disturbance.scale", spec.get("scale", 1.0))
    return SinusoidalDisturbance(offsets, all_terms, scale)


class SlipPulses:
    """Wheel-slip events: short rectangular body-frame disturbance pulses at random times (seeded).

    Pulses start as a Poisson process of rate ``rate_hz`` (counted from the end
    of the previous pulse, so they never overlap), last ``duration_s`` each,
    and push with ``sign_i * magnitude_i`` on each axis, the signs drawn per
    pulse and axis. They are generated lazily as time advances, so a run of
    any length is covered. A pulse holds on ``[start, end)``.

    Parameters
    ----------
    rate_hz : float
        Mean pulses per second [1/s]; 0 = none.
    duration_s : float
        Length of each pulse [s].
    magnitude : sequence of 3 float
        ``(f_x [m/s], f_y [m/s], f_w [rad/s])`` amplitudes in ``base_link``.
    rng : numpy.random.Generator
    """

    def __init__(self, rate_hz: float, duration_s: float, magnitude: Sequence[float],
                 rng: np.random.Generator) -> None:
        self.rate_hz = float(rate_hz)
        self.duration_s = float(duration_s)
        self.magnitude = tuple(float(m) for m in magnitude)
        self._rng = rng
        self.pulses: list[tuple[float, float, tuple[float, float, float]]] = []  # (start, end, value)
        self._horizon = 0.0  # pulses are known for every start before this time [s]
        #: True when pulses can occur at all.
        self.active = self.rate_hz > 0.0 and self.duration_s > 0.0 and any(m != 0.0 for m in self.magnitude)

    def _extend(self, until_s: float) -> None:
        while self.active and self._horizon <= until_s:
            gap = float(self._rng.exponential(1.0 / self.rate_hz))
            start = self._horizon + gap
            signs = self._rng.choice((-1.0, 1.0), size=3)
            value = tuple(float(s * m) for s, m in zip(signs, self.magnitude))
            self.pulses.append((start, start + self.duration_s, value))
            self._horizon = start + self.duration_s

    def value(self, time_s: float) -> tuple[float, float, float]:
        """The slip disturbance at ``time_s`` (zeros between pulses)."""
        if not self.active:
            return 0.0, 0.0, 0.0
        self._extend(time_s)
        for start, end, value in reversed(self.pulses):
            if start <= time_s < end:
                return value
            if end <= time_s:
                break
        return 0.0, 0.0, 0.0

    def edges(self, start_s: float, end_s: float) -> list[float]:
        """Pulse starts and ends strictly inside ``(start_s, end_s)`` [s], sorted."""
        if not self.active:
            return []
        self._extend(end_s)
        out = [t for s, e, _ in self.pulses for t in (s, e) if start_s < t < end_s]
        return sorted(out)
