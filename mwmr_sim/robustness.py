"""Robustness campaign: every controller over a grid of plant imperfections, N seeds per point.

Factors (levels of issue 10) and how each sets the base scenario's ``plant:`` block:

* ``noise_cm``: pose noise 0, 0.5, 1, 2 cm on x and y, with the matching yaw noise (1 cm <-> 10 mrad);
* ``delay_ms``: transport delay 0, 50, 100 ms, with a jitter of a fifth of it;
* ``wheel_radius_scale``: 0.95, 1, 1.05 (the half-lengths keep the base scenario's mismatch);
* ``drive_lag_ms``: the drives' time constant 0, 50, 150 ms (the acceleration limit stays);
* ``odom_rate_hz``: 10 or 50 Hz.

Design ``one_at_a_time`` (default) varies one factor at a time around the
base scenario (``realistic``: 1 cm, 50 ms, x 0.97, 50 ms, 50 Hz): 12 points
instead of the full grid's 216, so a campaign over 10 seeds takes minutes,
not hours, and each factor's curve -- and where an observer stops
helping along it -- is measured with everything else realistic.
``full`` runs the whole grid for interactions.

Seeds are Monte Carlo runs ``n_e`` of the base scenario spread evenly over
its range (each has its own start pose, disturbance scale and plant seed),
so a point's median is not biased towards the small disturbances of the
first runs.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from mwmr_control.share import load_yaml_mapping
from mwmr_control.validation import ConfigError, require_choice
from mwmr_sim.batch import CONTROLLERS, run_closed_loop
from mwmr_sim.executor import make_executor
from mwmr_sim.metrics import run_metrics
from mwmr_sim.scenario import load_scenario


@dataclass(frozen=True)
class Factor:
    """One swept imperfection.

    Attributes
    ----------
    name, label, unit : str
    levels : tuple of float
        In increasing severity where that has a meaning (for "where it stops helping").
    plant : callable
        Level -> the ``plant:`` keys it sets.
    center_of : callable
        The base scenario's plant config -> its level of this factor.
    """

    name: str
    label: str
    unit: str
    levels: tuple[float, ...]
    plant: Callable[[float], dict[str, Any]]
    center_of: Callable[[Any], float]


FACTORS: dict[str, Factor] = {f.name: f for f in (
    Factor("noise_cm", "pose noise (yaw: 10 mrad per cm)", "cm", (0.0, 0.5, 1.0, 2.0),
           lambda v: {"odom_position_noise_std_m": v / 100.0, "odom_yaw_noise_std_rad": v / 100.0},
           lambda p: round(100.0 * p.odom_position_noise_std_m, 6)),
    Factor("delay_ms", "odometry delay (jitter: a fifth of it)", "ms", (0.0, 50.0, 100.0),
           lambda v: {"odom_delay_s": v / 1000.0, "odom_delay_jitter_s": v / 5000.0},
           lambda p: round(1000.0 * p.odom_delay_s, 6)),
    Factor("wheel_radius_scale", "true / nominal wheel radius", "1", (0.95, 1.0, 1.05),
           lambda v: {"wheel_radius_scale": v}, lambda p: p.wheel_radius_scale),
    Factor("drive_lag_ms", "drive time constant", "ms", (0.0, 50.0, 150.0),
           lambda v: {"wheel_lag_time_constant_s": v / 1000.0},
           lambda p: round(1000.0 * p.wheel_lag_time_constant_s, 6)),
    Factor("odom_rate_hz", "odometry rate", "Hz", (10.0, 50.0),
           lambda v: {"odom_rate_hz": v}, lambda p: p.odom_rate_hz if p.odom_rate_hz > 0 else 10.0),
)}
DESIGNS = ("one_at_a_time", "full")


@dataclass(frozen=True)
class SweepSpec:
    """What a campaign runs.

    Attributes
    ----------
    base_scenario : str
        Scenario name or path whose plant is varied.
    levels : dict of str to tuple of float
        Levels per factor (:data:`FACTORS` names).
    design : str
        ``one_at_a_time`` or ``full``.
    seeds : int
        Monte Carlo runs per point.
    controllers : tuple of str
    duration_s : float or None
        Shorter runs (tests); None: the scenario's.
    """

    base_scenario: str = "realistic"
    levels: dict[str, tuple[float, ...]] = field(default_factory=lambda: {n: f.levels for n, f in FACTORS.items()})
    design: str = "one_at_a_time"
    seeds: int = 10
    controllers: tuple[str, ...] = CONTROLLERS
    duration_s: float | None = None

    def __post_init__(self) -> None:
        require_choice("design", self.design, DESIGNS)
        for name, levels in self.levels.items():
            require_choice("sweep factor", name, FACTORS)
            if not levels:
                raise ConfigError(f"levels.{name} = [] is invalid: allowed at least one level")
        for name in self.controllers:
            require_choice("controller", name, CONTROLLERS)
        if self.seeds < 1:
            raise ConfigError(f"seeds = {self.seeds!r} is invalid: allowed an integer >= 1")


def spec_from_file(path: Path, **overrides: Any) -> SweepSpec:
    """A :class:`SweepSpec` from YAML (keys: base_scenario, design, seeds, levels: {factor: [..]})."""
    data = load_yaml_mapping(path, "sweep")
    allowed = {"base_scenario", "design", "seeds", "levels", "controllers", "duration_s"}
    for key in data:
        if key not in allowed:
            raise ConfigError(f"sweep.{key} is invalid: allowed {', '.join(sorted(allowed))}")
    if "levels" in data:
        data["levels"] = {k: tuple(float(v) for v in vs) for k, vs in dict(data["levels"]).items()}
    if "controllers" in data:
        data["controllers"] = tuple(data["controllers"])
    data.update({k: v for k, v in overrides.items() if v is not None})
    return SweepSpec(**data)


@dataclass(frozen=True)
class SweepPoint:
    """One combination of factor levels."""

    index: int
    values: dict[str, float]
    varied: str  # the factor varied from the base ("base" for the base point, "grid" in a full design)

    @property
    def label(self) -> str:
        if self.varied in FACTORS:
            return f"{self.varied} = {self.values[self.varied]:g}"
        return self.varied if self.varied != "grid" else ", ".join(f"{k}={v:g}" for k, v in self.values.items())


def base_levels(spec: SweepSpec) -> dict[str, float]:
    """Each factor's level in the base scenario."""
    plant = load_scenario(spec.base_scenario).plant
    return {name: float(FACTORS[name].center_of(plant)) for name in spec.levels}


def sweep_points(spec: SweepSpec) -> list[SweepPoint]:
    """The points of the design, the base point first for ``one_at_a_time``."""
    center = base_levels(spec)
    points: list[SweepPoint] = []
    if spec.design == "full":
        names = list(spec.levels)
        for combo in itertools.product(*(spec.levels[n] for n in names)):
            points.append(SweepPoint(len(points), dict(zip(names, combo)), "grid"))
        return points
    points.append(SweepPoint(0, dict(center), "base"))
    for name, levels in spec.levels.items():
        for level in levels:
            if math.isclose(level, center[name], rel_tol=0.0, abs_tol=1e-9):
                continue
            points.append(SweepPoint(len(points), {**center, name: float(level)}, name))
    return points


def seed_runs(spec: SweepSpec) -> list[int]:
    """Monte Carlo run indices spread evenly over the base scenario's runs (the last one included)."""
    total = load_scenario(spec.base_scenario).runs
    count = min(spec.seeds, total)
    return sorted({int(round(total * (i + 1) / count)) for i in range(count)})


def plant_overrides(spec: SweepSpec, point: SweepPoint) -> dict[str, Any]:
    """The scenario override (a complete ``plant:`` block) of one point."""
    source = load_scenario(spec.base_scenario).source
    plant = dict(source.get("plant") or {})
    for name, value in point.values.items():
        plant.update(FACTORS[name].plant(value))
    overrides: dict[str, Any] = {"plant": plant}
    if spec.duration_s is not None:
        overrides["duration_s"] = spec.duration_s
    return overrides


def _run_task(task: tuple[str, dict[str, Any], int, str, int]) -> dict[str, Any]:
    """One run: the compact record the campaign keeps (a worker process runs it)."""
    scenario_name, overrides, point_index, controller, run_index = task
    scenario = load_scenario(scenario_name, run_index, overrides)
    log = run_closed_loop(scenario, controller)
    m = run_metrics(log, scenario)
    return {
        "point": point_index, "controller": controller, "run_index": run_index,
        "iae": float(sum(m["iae"])), "iae_disturbance": float(sum(m["iae_disturbance"])),
        "steady_position_m": float(max(m["steady_max_abs_error"][:2])),
        "steady_heading_rad": float(m["steady_max_abs_error"][2]),
        "chattering_rad_s2": m["chattering_rad_s2"], "constraint_violations": m["constraint_violations"],
        "non_finite_commands": m["non_finite_commands"], "observer_resets": m["observer_resets"],
        "estimate_rejections": m["estimate_rejections"], "uncompensated_steps": m["uncompensated_steps"],
        "solver_failures": m["solver_failures"], "wall_time_s": log.wall_time_s,
    }


def run_sweep(spec: SweepSpec, jobs: int = 1, progress: Any = None, dask: str | None = None) -> dict[str, Any]:
    """Run the campaign; returns the JSON-able result (records, per-point summary, break points).

    Parameters
    ----------
    spec : SweepSpec
    jobs : int
        Local worker processes.
    progress : object with ``update(n)`` and ``close()``, optional
        A progress bar (tqdm) advanced once per run.
    dask : str, optional
        A Dask scheduler address: the runs go to that cluster's workers.
    """
    started = time.perf_counter()
    points = sweep_points(spec)
    runs = seed_runs(spec)
    tasks = [(spec.base_scenario, plant_overrides(spec, p), p.index, c, r)
             for p in points for r in runs for c in spec.controllers]
    with make_executor(jobs, dask) as executor:
        records = executor.map(_run_task, tasks, progress)
    if progress is not None:
        progress.close()
    summary = summarize_sweep(records, points, spec.controllers)
    return {
        "base_scenario": spec.base_scenario, "design": spec.design, "seeds": runs,
        "controllers": list(spec.controllers), "levels": {k: list(v) for k, v in spec.levels.items()},
        "base_levels": base_levels(spec), "duration_s": spec.duration_s,
        "points": [{"index": p.index, "label": p.label, "varied": p.varied, "values": p.values} for p in points],
        "summary": summary, "breaks": stops_helping(summary, points, spec),
        "records": records, "runs": len(records), "wall_time_s": time.perf_counter() - started,
    }


SUMS = ("constraint_violations", "non_finite_commands", "observer_resets", "estimate_rejections",
        "uncompensated_steps", "solver_failures")
MEDIANS = ("iae", "iae_disturbance", "steady_position_m", "steady_heading_rad", "chattering_rad_s2")


def summarize_sweep(records: Sequence[Mapping[str, Any]], points: Sequence[SweepPoint],
                    controllers: Sequence[str]) -> list[dict[str, Any]]:
    """Per point and controller: medians over seeds of :data:`MEDIANS`, sums of :data:`SUMS`."""
    out = []
    for point in points:
        for controller in controllers:
            rows = [r for r in records if r["point"] == point.index and r["controller"] == controller]
            if not rows:
                continue
            entry: dict[str, Any] = {"point": point.index, "controller": controller, "runs": len(rows)}
            entry.update({f"median_{k}": float(np.median([r[k] for r in rows])) for k in MEDIANS})
            entry.update({k: int(sum(r[k] for r in rows)) for k in SUMS})
            out.append(entry)
    return out


def _lookup(summary: Sequence[Mapping[str, Any]], point: int, controller: str) -> Mapping[str, Any] | None:
    for entry in summary:
        if entry["point"] == point and entry["controller"] == controller:
            return entry
    return None


def factor_curve(summary: Sequence[Mapping[str, Any]], points: Sequence[SweepPoint], factor: str,
                 controller: str, key: str) -> tuple[list[float], list[float]]:
    """``(levels, medians of key)`` along one factor (the base point included), for one controller."""
    pairs = []
    for point in points:
        if point.varied in (factor, "base"):
            entry = _lookup(summary, point.index, controller)
            if entry is not None:
                pairs.append((point.values[factor], entry[key]))
    pairs.sort()
    return [p[0] for p in pairs], [p[1] for p in pairs]


def stops_helping(summary: Sequence[Mapping[str, Any]], points: Sequence[SweepPoint],
                  spec: SweepSpec) -> dict[str, dict[str, Any]]:
    """Per factor and observer: the first level where its median IAE or steady error is no better than plain MPC's.

    ``None`` means it helps at every level of the grid. Only for the
    one-at-a-time design (a full grid has no single curve per factor).
    """
    if spec.design != "one_at_a_time" or "mpc" not in spec.controllers:
        return {}
    out: dict[str, dict[str, Any]] = {}
    for factor in spec.levels:
        out[factor] = {}
        for controller in spec.controllers:
            if controller == "mpc":
                continue
            found = None
            levels, ours = factor_curve(summary, points, factor, controller, "median_iae")
            _, plain = factor_curve(summary, points, factor, "mpc", "median_iae")
            _, ours_steady = factor_curve(summary, points, factor, controller, "median_steady_position_m")
            _, plain_steady = factor_curve(summary, points, factor, "mpc", "median_steady_position_m")
            for level, a, b, c, d in zip(levels, ours, plain, ours_steady, plain_steady):
                if a >= b or (d > 0.0 and c >= d):  # no steady window in runs shorter than 20 s
                    found = level
                    break
            best_ratio = min((b / a for a, b in zip(ours, plain) if a > 0), default=None)
            out[factor][controller] = {"stops_helping_at": found, "worst_iae_ratio_mpc_over_observer": best_ratio}
    return out


# ------------------------------------------------------------------ output
def markdown_tables(result: Mapping[str, Any]) -> str:
    """The campaign's tables (markdown, for the README)."""
    from mwmr_sim.plots import LABELS

    controllers = result["controllers"]
    points = result["points"]
    summary = result["summary"]
    seeds = result["seeds"]
    lines = [f"Robustness campaign on `{result['base_scenario']}` ({result['design'].replace('_', ' ')}, "
             f"{len(points)} points x {len(controllers)} controllers x {len(seeds)} seeds (runs "
             f"{', '.join(map(str, seeds))}), {result['runs']} runs, {result['wall_time_s'] / 60:.1f} min). "
             "Medians over seeds; IAE = x + y + phi [m s + rad s]; steady = max |position error| over t >= 20 s; "
             "chattering = total variation of the wheel commands per second."]

    def table(title: str, key: str, scale: float, fmt: str) -> None:
        lines.append("")
        lines.append(f"**{title}**")
        lines.append("")
        lines.append("| point | " + " | ".join(LABELS.get(c, c) for c in controllers) + " |")
        lines.append("|---|" + "---|" * len(controllers))
        for p in points:
            cells = []
            for c in controllers:
                entry = _lookup(summary, p["index"], c)
                cells.append("-" if entry is None else format(scale * entry[key], fmt))
            lines.append(f"| {p['label']} | " + " | ".join(cells) + " |")

    table("Median tracking IAE [m s + rad s]", "median_iae", 1.0, ".2f")
    table("Median steady position error [mm]", "median_steady_position_m", 1e3, ".1f")
    table("Median disturbance-estimation IAE [m + rad]", "median_iae_disturbance", 1.0, ".2f")
    table("Median wheel-command chattering [rad/s^2]", "median_chattering_rad_s2", 1.0, ".1f")
    lines.append("")
    lines.append("**Safety, summed over every point and seed**")
    lines.append("")
    lines.append("| controller | constraint violations | non-finite commands | observer resets | estimate "
                 "rejections | uncompensated steps | solver failures |")
    lines.append("|---|---|---|---|---|---|---|")
    for c in controllers:
        rows = [e for e in summary if e["controller"] == c]
        lines.append(f"| {LABELS.get(c, c)} | " + " | ".join(str(sum(e[k] for e in rows)) for k in SUMS) + " |")
    breaks = result.get("breaks") or {}
    if breaks:
        lines.append("")
        lines.append("**Where each observer stops helping** (first level, in the grid's order, at which its median "
                     "IAE or steady error is no better than plain MPC's; none = helps at every level)")
        lines.append("")
        observers = [c for c in controllers if c != "mpc"]
        lines.append("| factor | " + " | ".join(LABELS.get(c, c) for c in observers) + " |")
        lines.append("|---|" + "---|" * len(observers))
        for factor, per in breaks.items():
            cells = []
            for c in observers:
                info = per.get(c, {})
                at = info.get("stops_helping_at")
                ratio = info.get("worst_iae_ratio_mpc_over_observer")
                unit = FACTORS[factor].unit
                text = "none" if at is None else f"{at:g}" + ("" if unit == "1" else f" {unit}")
                cells.append(text + ("" if ratio is None else f" (IAE >= {ratio:.1f}x better)"))
            lines.append(f"| {factor} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_outputs(result: Mapping[str, Any], out: Path, plots: bool = True) -> list[Path]:
    """``robustness.json``, ``robustness.md`` and the figures in ``out``; returns the written paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "robustness.json", out / "robustness.md"]
    paths[0].write_text(json.dumps(result, indent=2))
    paths[1].write_text(markdown_tables(result) + "\n")
    if plots and result["design"] == "one_at_a_time":
        from mwmr_sim.plots import plot_sweep_factor, plot_sweep_overview

        points = [SweepPoint(p["index"], p["values"], p["varied"]) for p in result["points"]]
        for factor, name in (("noise_cm", "iae_vs_noise.png"), ("delay_ms", "iae_vs_delay.png")):
            if factor in result["levels"]:
                paths.append(plot_sweep_factor(result, points, factor, out / "figures" / name))
        paths.append(plot_sweep_overview(result, points, out / "figures" / "robustness_overview.png"))
    return paths
