"""The robustness campaign on a reduced grid: points, seeds, tables, figures, break points."""

import json

import pytest

from mwmr_control.validation import ConfigError
from mwmr_sim.robustness import SweepSpec, seed_runs, sweep_points
from mwmr_sim.tools.experiment import main as experiment_main


def test_one_at_a_time_design_varies_one_factor_around_the_base():
    spec = SweepSpec(seeds=3)
    points = sweep_points(spec)
    base = points[0].values
    assert base == {"noise_cm": 1.0, "delay_ms": 50.0, "wheel_radius_scale": 0.97, "drive_lag_ms": 50.0,
                    "odom_rate_hz": 50.0}
    assert len(points) == 12  # 1 + 3 + 2 + 3 + 2 + 1
    for point in points[1:]:
        changed = [k for k in base if point.values[k] != base[k]]
        assert changed == [point.varied]
    assert len(sweep_points(SweepSpec(design="full"))) == 4 * 3 * 3 * 3 * 2
    assert seed_runs(spec) == [10, 20, 30]
    with pytest.raises(ConfigError, match="sweep factor"):
        SweepSpec(levels={"gravity": (1.0,)})


def test_reduced_sweep_writes_tables_figures_and_break_points(tmp_path):
    sweep = tmp_path / "small.yaml"
    sweep.write_text("base_scenario: realistic\nseeds: 1\nlevels:\n  noise_cm: [0.0, 2.0]\n  delay_ms: [0.0, 100.0]\n")
    out = tmp_path / "out"
    code = experiment_main(["--sweep", str(sweep), "--controllers", "mpc,avpsmo", "--duration", "22",
                            "--out", str(out), "--jobs", "1", "--quiet"])
    assert code == 0
    result = json.loads((out / "robustness.json").read_text())
    assert [p["label"] for p in result["points"]] == ["base", "noise_cm = 0", "noise_cm = 2", "delay_ms = 0",
                                                       "delay_ms = 100"]
    assert result["runs"] == 5 * 2 * 1 and len(result["summary"]) == 10
    for entry in result["summary"]:
        assert entry["constraint_violations"] == 0 and entry["non_finite_commands"] == 0
    assert set(result["breaks"]) == {"noise_cm", "delay_ms"}
    table = (out / "robustness.md").read_text()
    assert "| noise_cm = 2 |" in table and "Where each observer stops helping" in table
    for name in ("iae_vs_noise", "iae_vs_delay", "robustness_overview"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 10_000
