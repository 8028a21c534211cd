"""What ``mwmr tune`` may change, and within which bounds: the paper's constraints as search bounds.

One :class:`Dimension` per free parameter of each observer (and of the MPC,
optionally). A vector gain (one value per axis x, y, phi) is searched as one
number applied to all three axes: the cases are symmetric enough, and it
keeps a 12-parameter AVPSMO study tractable. Every bound lies inside the
field's schema range (``mwmr_control.schema``) and obeys the paper:

* AVPSMO (eq. 36): eta1 > 1, 0 < eta2 < 1, eta3 > 1; gains and rates > 0;
  delta (the "constant going to infinity") is not searched;
* DPSMO: the text asks 0 < eps1 < 1 < eps2 but lists eps1 = 1.5, eps2 = 0.5;
  the law is symmetric in (K3, eps1) <-> (K4, eps2), so one power > 1 and
  one < 1 is the constraint: eps1 in (1, 3], eps2 in (0, 1);
* ATSMDO: n < m <= 2n (the paper's 2n > m > n, widened to keep its own
  m = 2, n = 1), as the ratios 2/1, 3/2, 4/3, 5/3;
* NESO: 0 < epsilon < 1 (g(e) = e as the paper);
* SMDO: K1, K2 > 0.

Inside those, a practical range: at T = 0.1 s an observer whose gain near
s = 0 exceeds 2/T = 20 1/s is unstable in discrete time, so no linear gain
is searched beyond ~30 1/s, and NESO's epsilon not below 0.02 s. The
defaults (the paper's values, our K_i(0)) lie inside every range, so a
study can start from them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from mwmr_control.mpc_config import MpcConfig
from mwmr_control.observers import OBSERVERS
from mwmr_control.schema import Spec, schema


@dataclass(frozen=True)
class Dimension:
    """One searched number.

    Attributes
    ----------
    name : str
        The optuna parameter name (the config field's, ``mpc.`` prefixed for the MPC).
    field : str
        Config field it sets.
    low, high : float
        Search bounds (inclusive; open schema ends are kept out by a margin).
    log : bool
        Search on a log scale (gains spanning decades).
    per_axis : bool
        The field is a 3-vector (x, y, phi): the value goes to every axis.
    choices : tuple of str, optional
        Categorical instead of a range (ATSMDO's m/n as ``"m/n"``).
    unit : str
    """

    name: str
    field: str
    low: float = 0.0
    high: float = 0.0
    log: bool = True
    per_axis: bool = True
    choices: tuple[str, ...] | None = None
    unit: str = ""


def _gain(field: str, low: float, high: float, unit: str = "") -> Dimension:
    return Dimension(field, field, low, high, True, True, None, unit)


def _scalar(field: str, low: float, high: float, log: bool = False) -> Dimension:
    return Dimension(field, field, low, high, log, False)


#: ATSMDO's admissible (m, n) with n < m <= 2n, as distinct ratios.
ATSMDO_POWERS = ("2/1", "3/2", "4/3", "5/3")

SPACES: dict[str, tuple[Dimension, ...]] = {
    "avpsmo": (
        _gain("k1_initial", 0.3, 30.0, "1/s"), _gain("k2_initial", 0.01, 10.0, "m/s"),
        _gain("k3_initial", 0.1, 30.0), _gain("k4_initial", 0.01, 10.0),
        _gain("xi", 1e-3, 10.0), _gain("varsigma", 1e-3, 10.0), _gain("kappa", 1e-3, 10.0),
        _gain("sigma", 1e-3, 10.0),
        _scalar("eta1", 1.001, 3.0), _scalar("eta2", 0.01, 0.99), _scalar("eta3", 1.001, 3.0),
        _scalar("boundary_layer", 0.005, 2.0, log=True),
    ),
    "dpsmo": (
        _gain("k1", 0.3, 30.0, "1/s"), _gain("k2", 0.01, 10.0, "m/s"), _gain("k3", 0.1, 30.0),
        _gain("k4", 0.01, 10.0),
        _scalar("epsilon1", 1.001, 3.0), _scalar("epsilon2", 0.01, 0.99),
        _scalar("boundary_layer", 0.005, 2.0, log=True),
    ),
    "smdo": (
        _gain("k1", 0.3, 30.0, "1/s"), _gain("k2", 0.01, 10.0, "m/s"),
        _scalar("boundary_layer", 0.005, 2.0, log=True),
    ),
    "atsmdo": (
        _gain("k1", 0.01, 10.0, "s"), _gain("k2", 0.001, 10.0), _gain("k3", 0.3, 30.0, "1/s"),
        _gain("k4", 0.001, 10.0, "m/s"), _scalar("rho", 1e-3, 10.0, log=True),
        _scalar("boundary_layer", 0.005, 2.0, log=True),
        Dimension("m_over_n", "m_over_n", log=False, per_axis=False, choices=ATSMDO_POWERS),
    ),
    "neso": (_scalar("epsilon", 0.02, 0.99, log=True),),
}

#: MPC weights, searched as three multipliers' targets: Q's position and velocity parts, and P.
MPC_SPACE: tuple[Dimension, ...] = (
    Dimension("mpc.q_position", "state_weights", 1.0, 1e4, True, False, None, "1/m^2"),
    Dimension("mpc.q_velocity", "state_weights", 0.1, 1e3, True, False, None, "s^2/m^2"),
    Dimension("mpc.p_rate", "input_rate_weights", 0.01, 1e2, True, False, None, "1/(N m)^2"),
)

TUNABLE = tuple(SPACES)


def _inside(spec: Spec, value: float) -> bool:
    lo_ok = value > spec.lower if spec.lower_open else value >= spec.lower
    hi_ok = value < spec.upper if spec.upper_open else value <= spec.upper
    return lo_ok and hi_ok


def check_space(observer: str) -> None:
    """Raise ``AssertionError`` if a bound leaves the field's schema range (a test calls it for every space)."""
    specs = {name: spec for name, spec, _ in schema(OBSERVERS[observer][1])}
    for dim in SPACES[observer]:
        if dim.choices is not None:
            continue
        spec = specs[dim.field]
        assert _inside(spec, dim.low) and _inside(spec, dim.high), (observer, dim.name, spec.range_text())


def config_values(observer: str, params: dict[str, Any]) -> dict[str, Any]:
    """Config field values of an observer from a trial's parameters."""
    out: dict[str, Any] = {}
    for dim in SPACES[observer]:
        value = params[dim.name]
        if dim.choices is not None:  # "m/n"
            m, n = (int(v) for v in str(value).split("/"))
            out["m"], out["n"] = m, n
        elif dim.per_axis:
            out[dim.field] = (float(value),) * 3
        else:
            out[dim.field] = float(value)
    return out


def mpc_values(params: dict[str, Any]) -> dict[str, Any]:
    """MPC field values from a trial's ``mpc.*`` parameters (absent: no change)."""
    if "mpc.q_position" not in params:
        return {}
    qp, qv = float(params["mpc.q_position"]), float(params["mpc.q_velocity"])
    return {"state_weights": (qp, qp, qp, qv, qv, qv), "input_rate_weights": (float(params["mpc.p_rate"]),) * 4}


def default_params(observer: str, config: Any, mpc: MpcConfig | None = None) -> dict[str, Any]:
    """A trial's parameters equal to ``config`` (and ``mpc``): where a study starts.

    Vector fields use their x entry; a value outside the search range is clipped into it.
    """
    out: dict[str, Any] = {}
    for dim in SPACES[observer]:
        if dim.choices is not None:
            ratio = f"{config.m}/{config.n}"
            out[dim.name] = ratio if ratio in dim.choices else dim.choices[0]
            continue
        value = getattr(config, dim.field)
        value = float(value[0] if isinstance(value, tuple) else value)
        out[dim.name] = min(max(value, dim.low), dim.high)
    if mpc is not None:
        out["mpc.q_position"] = min(max(float(mpc.state_weights[0]), 1.0), 1e4)
        out["mpc.q_velocity"] = min(max(float(mpc.state_weights[3]), 0.1), 1e3)
        out["mpc.p_rate"] = min(max(float(mpc.input_rate_weights[0]), 0.01), 1e2)
    return out


def suggest(trial: Any, observer: str, tune_mpc: bool) -> dict[str, Any]:
    """Ask an optuna trial for every parameter of the space."""
    out: dict[str, Any] = {}
    for dim in SPACES[observer] + (MPC_SPACE if tune_mpc else ()):
        if dim.choices is not None:
            out[dim.name] = trial.suggest_categorical(dim.name, list(dim.choices))
        else:
            out[dim.name] = trial.suggest_float(dim.name, dim.low, dim.high, log=dim.log)
    return out


def describe(observer: str, tune_mpc: bool) -> list[str]:
    """One line per dimension, for the study's record and ``--help``-like output."""
    lines = []
    for dim in SPACES[observer] + (MPC_SPACE if tune_mpc else ()):
        if dim.choices is not None:
            lines.append(f"{dim.name} in {{{', '.join(dim.choices)}}}")
        else:
            scale = "log" if dim.log else "linear"
            axes = " (all three axes)" if dim.per_axis else ""
            lines.append(f"{dim.name} in [{dim.low:g}, {dim.high:g}] {scale}{axes}")
    return lines

