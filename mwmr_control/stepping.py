"""When the loop steps: the observer's sample rule and the lockstep exact-stamp synchronizer.

Pure Python, integer-nanosecond stamps, no clock of its own: the nodes, the
batch runner and the log re-run call the same rules.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from mwmr_control import reasons as R
from mwmr_control.frames import NS_PER_S
from mwmr_control.schema import param, validate_fields


@dataclass(frozen=True)
class StepperConfig:
    """How the observer steps between odometry samples."""

    max_gap_s: float = param(1.0, "an odometry gap longer than this restarts the observer", "s", lower=1e-3,
                             upper=60.0)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class StepDecision:
    """What to do with an accepted odometry sample.

    Attributes
    ----------
    reason : str
        ``ok``, ``observer_first_sample``, ``observer_gap`` or ``observer_clock_back``.
    dt_s : float or None
        Time since the previous sample [s]; ``None`` means (re)start the
        observer at this sample.
    """

    reason: str
    dt_s: float | None

    @property
    def restart(self) -> bool:
        return self.dt_s is None


class ObserverStepper:
    """The one rule for stepping an observer: first sample, dt from stamps, gaps, a clock that goes back.

    * first sample: start (``dt = None``);
    * ``dt`` = stamp difference; a gap longer than ``max_gap_s`` restarts;
    * a stamp before the previous one (a new simulation, a replay looping)
      restarts once at the new time, instead of at every later sample;
    * an equal stamp never reaches here (the gate refuses it as frozen).
    """

    def __init__(self, config: StepperConfig | None = None) -> None:
        self.config = config or StepperConfig()
        self._last_ns: int | None = None

    def reset(self) -> None:
        """The next sample starts the observer again."""
        self._last_ns = None

    def step(self, stamp_ns: int) -> StepDecision:
        """Decide for the accepted sample stamped ``stamp_ns`` and remember it."""
        last, self._last_ns = self._last_ns, stamp_ns
        if last is None:
            return StepDecision(R.OBSERVER_FIRST_SAMPLE, None)
        if stamp_ns <= last:
            return StepDecision(R.OBSERVER_CLOCK_BACK, None)
        dt = (stamp_ns - last) / NS_PER_S
        if dt > self.config.max_gap_s:
            return StepDecision(R.OBSERVER_GAP, None)
        return StepDecision(R.OK, dt)


class ExactStampSync:
    """Lockstep: gather the inputs of one stamp; release them together once all have arrived.

    Parameters
    ----------
    required : tuple of str
        Input names that must be present for a stamp (e.g. odometry and
        reference, plus the estimate when compensating).

    A stamp older than the last released one can never be answered and is
    dropped, so memory stays bounded whatever arrives.
    """

    def __init__(self, required: tuple[str, ...]) -> None:
        self.required = required
        self._buffers: dict[str, dict[int, Any]] = {name: {} for name in required}
        self._released: int | None = None

    def put(self, name: str, stamp_ns: int, value: Any) -> dict[str, Any] | None:
        """Add one input; returns ``{name: value}`` for ``stamp_ns`` when it is complete, else None."""
        if name not in self._buffers or (self._released is not None and stamp_ns <= self._released):
            return None
        self._buffers[name][stamp_ns] = value
        if not all(stamp_ns in buffer for buffer in self._buffers.values()):
            return None
        self._released = stamp_ns
        out = {n: buffer.pop(stamp_ns) for n, buffer in self._buffers.items()}
        for buffer in self._buffers.values():
            for old in [s for s in buffer if s < stamp_ns]:
                del buffer[old]
        return out

    def pending(self) -> int:
        """Inputs buffered and not yet released (for tests and diagnostics)."""
        return sum(len(b) for b in self._buffers.values())


class ObserverRunner:
    """An observer behind the one stepping rule and the estimate check: what the node, the batch runner
    and the log re-run all call.

    Parameters
    ----------
    observer : DisturbanceObserver
    stepper : ObserverStepper
    gate : InputGate
        Judges the observer's own output (finite, within what the wheels could compensate).
    """

    def __init__(self, observer: Any, stepper: ObserverStepper, gate: Any) -> None:
        self.observer, self.stepper, self.gate = observer, stepper, gate

    def restart(self) -> None:
        """Forget the observer's state; the next sample starts it at the measured pose."""
        self.observer.reset()
        self.stepper.reset()

    def update(self, stamp_ns: int, pose: Any, wheels: Any) -> tuple[str, Any]:
        """One accepted odometry sample with the wheel speeds applied since the previous one.

        Returns ``(reason, estimate (3,) or None)``: ``None`` when the estimate
        was refused (the observer is restarted and nothing is published).
        """
        decision = self.stepper.step(stamp_ns)
        if decision.restart:
            self.observer.reset()
            estimate = self.observer.update(pose, wheels, 0.0)  # starts at the measured pose: estimate 0
        else:
            estimate = self.observer.update(pose, wheels, decision.dt_s)
        verdict = self.gate.judge_estimate_value(estimate)
        if not verdict.accepted:
            self.restart()
            return R.OBSERVER_RESET_DIVERGENCE, None
        return decision.reason, verdict.value
