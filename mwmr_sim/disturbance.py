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
        self._tables = [
            tuple((t.amplitude, t.frequency_rad_s, t.phase_rad, t.function == "sin") for t in axis) for axis in self.terms
        ]

    def components(self, time_s: float) -> tuple[float, float, float]:
        """``f(t)`` as three floats (fast path for the integrator)."""
        out = []
        for offset, table in zip(self.offsets.tolist(), self._tables):
            value = offset
            for amplitude, frequency, phase, is_sin in table:
                arg = frequency * time_s + phase
                value += amplitude * (math.sin(arg) if is_sin else math.cos(arg))
            out.append(self.scale * value)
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
