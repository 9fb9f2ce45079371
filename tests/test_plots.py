"""Figures: every PNG is written and valid; the geometry and densities behind them are right."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import integrate

from smfbench.config import NavigationConfig, load_filter
from smfbench.errors import ResultsError
from smfbench.figures import (
    ellipse_params,
    noise_pdf,
    plot,
    position_outliers,
    render,
    sliding_rmse,
)
from smfbench.sim.noise import NoiseModel
from smfbench.store.results import sha256_file
from smfbench.studies.filter_study import run_filter_study
from smfbench.studies.options import RunOptions
from smfbench.studies.runner import run_study

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
NAV_FIGURES = (
    "trajectories.png",
    "success_rates.png",
    "rmse_grid.png",
    "position_error_cdf.png",
    "sliding_rmse.png",
    "inputs.png",
    "speed_profiles.png",
    "noise_pdfs.png",
)
FILTER_FIGURES = (
    "filter_trajectory.png",
    "sliding_rmse.png",
    "position_error_cdf.png",
    "noise_pdfs.png",
)


@pytest.fixture(scope="module")
def nav_study(tmp_path_factory) -> Path:
    """A tiny mixed-noise navigation study (2 trials, both with steps)."""
    out = tmp_path_factory.mktemp("nav") / "mixed"
    cfg = NavigationConfig.model_validate(
        {
            "name": "mixed",
            "trials": 2,
            "noise": {
                "measurement": {
                    "type": "mixed",
                    "bound": [0.1, 0.1, 0.05, 0.1],
                    "outlier_prob": 0.05,
                }
            },
        }
    )
    run_study(cfg, out, RunOptions(jobs=1, save_steps=2, progress=False))
    return out


@pytest.fixture(scope="module")
def filter_study(tmp_path_factory) -> Path:
    """A tiny filter study (2 trials per noise type, both with steps)."""
    out = tmp_path_factory.mktemp("filter") / "filter"
    run_filter_study(
        load_filter(CONFIGS / "filter.yaml", ["trials=2"]),
        out,
        RunOptions(jobs=1, save_steps=2, progress=False),
    )
    return out


def assert_pngs(paths: list[Path], folder: Path, names: tuple[str, ...]) -> None:
    assert sorted(p.name for p in paths) == sorted(names)
    for name in names:
        data = (folder / name).read_bytes()
        assert data[:8] == PNG_MAGIC, name
        assert len(data) > 5_000, name


def test_navigation_study_writes_every_figure(nav_study, tmp_path):
    paths = plot(nav_study, tmp_path / "figs")
    assert_pngs(paths, tmp_path / "figs", NAV_FIGURES)


def test_navigation_figures_default_to_the_plots_subfolder(nav_study):
    paths = plot(nav_study)
    assert {p.parent for p in paths} == {nav_study / "plots"}


def test_filter_study_writes_every_figure(filter_study, tmp_path):
    paths = plot(filter_study, tmp_path / "figs")
    assert_pngs(paths, tmp_path / "figs", FILTER_FIGURES)


def test_folder_without_meta_is_a_results_error(tmp_path):
    with pytest.raises(ResultsError, match="no meta.json"):
        plot(tmp_path)


def test_study_without_steps_asks_for_save_steps(tmp_path):
    (tmp_path / "meta.json").write_text(json.dumps({"study": "navigation", "config": {}}))
    with pytest.raises(ResultsError, match="re-run with --save-steps K"):
        plot(tmp_path)


def test_ellipse_params_recover_axes_and_angle():
    a, b, angle = 0.3, 0.1, math.radians(30.0)
    R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    P = R @ np.diag([a * a, b * b]) @ R.T
    w, h, deg = ellipse_params(P)
    assert (w, h) == pytest.approx((2 * a, 2 * b))
    assert deg % 180.0 == pytest.approx(30.0)
    # the 2-sigma ellipse of a covariance is the shape 4 P: axes twice as long
    w2, h2, _ = ellipse_params(P, 4.0)
    assert (w2, h2) == pytest.approx((4 * a, 4 * b))


@pytest.mark.parametrize(
    "kind, p, scale",
    [
        ("gaussian", 0.0, (3.0, 5.0)),
        ("uniform", 0.0, (3.0, 5.0)),
        ("mixed", 0.05, (3.0, 5.0)),
        ("mixed", 0.2, (4.0, 4.0)),
    ],
)
def test_noise_pdf_integrates_to_one_with_the_model_variance(kind, p, scale):
    model = NoiseModel(kind, (0.1,), p, scale)
    edge = 0.1 * (scale[1] + 2.0)
    pts = sorted({-0.1 * scale[1], -0.1 * scale[0], -0.1, 0.0, 0.1, 0.1 * scale[0], 0.1 * scale[1]})

    def pdf(x):
        return float(noise_pdf(model, np.array([x]))[0])

    mass = integrate.quad(pdf, -edge, edge, points=pts, limit=200)[0]
    var = integrate.quad(lambda x: x * x * pdf(x), -edge, edge, points=pts, limit=200)[0]
    assert mass == pytest.approx(1.0, abs=1e-6)
    assert var == pytest.approx(float(model.variance()[0]), rel=1e-5)


def test_sliding_rmse_by_hand():
    out = sliding_rmse(np.array([3.0, 4.0, 0.0]), window=2)
    assert out == pytest.approx([3.0, math.sqrt(12.5), math.sqrt(8.0)])


def test_position_outliers_flag_errors_beyond_twice_the_bound():
    df = pd.DataFrame(
        {
            "true_px": [0.0, 0.0, 0.0],
            "true_py": [0.0, 0.0, 0.0],
            "meas_px": [0.15, 0.25, 0.0],
            "meas_py": [0.0, 0.0, -0.3],
        }
    )
    assert position_outliers(df, [0.1, 0.1]).tolist() == [False, True, True]


# ---------------------------------------------------------------------------------------------
# what each figure draws, read back from the matplotlib objects


@pytest.fixture(scope="module")
def nav_drawn(nav_study, tmp_path_factory):
    """{png name: Figure} of the navigation study."""
    done = render(nav_study, tmp_path_factory.mktemp("navfigs"))
    assert done.skipped == []
    return {d.path.name: d.figure for d in done.drawn}


@pytest.fixture(scope="module")
def filter_drawn(filter_study, tmp_path_factory):
    """{png name: Figure} of the filter study."""
    done = render(filter_study, tmp_path_factory.mktemp("filterfigs"))
    return {d.path.name: d.figure for d in done.drawn}


def _data_axes(fig):
    return [ax for ax in fig.axes if ax.get_xlabel() or ax.lines or ax.patches]


def test_trajectories_draw_each_saved_trial_of_each_controller_and_its_ellipses(
    nav_study, nav_drawn
):
    fig = nav_drawn["trajectories.png"]
    steps = pd.read_parquet(nav_study / "steps.parquet")
    ctrls = ["smf_mpc", "ukf_mpc", "r_mpc"]
    axes = fig.axes[: len(ctrls)]
    for ax, c in zip(axes, ctrls, strict=True):
        assert ax.get_title().startswith(c)
        sel = steps[steps["controller"] == c]
        trial_lines = [ln for ln in ax.lines if ln.get_label().startswith("trial ")]
        assert len(trial_lines) == sel["trial"].nunique() == 2
        for ln, (_, df) in zip(trial_lines, sel.groupby("trial"), strict=True):
            df = df.sort_values("step")
            np.testing.assert_array_equal(ln.get_xdata(), df["true_px"].to_numpy())
            np.testing.assert_array_equal(ln.get_ydata(), df["true_py"].to_numpy())
        first = sel[sel["trial"] == sel["trial"].min()]
        ellipses = [p for p in ax.patches if type(p).__name__ == "Ellipse"]
        assert len(ellipses) == math.ceil(len(first) / 15)
        xmin, xmax = ax.get_xlim()
        assert xmin <= first["true_px"].min() and first["true_px"].max() <= xmax


def test_success_bars_are_the_stored_success_rates_with_legend_per_controller(nav_study, nav_drawn):
    ax = nav_drawn["success_rates.png"].axes[0]
    trials = pd.read_parquet(nav_study / "trials.parquet")
    labels = [t.get_text() for t in nav_drawn["success_rates.png"].legends[0].get_texts()]
    assert labels == ["smf_mpc", "ukf_mpc", "r_mpc"]
    bars = [p for p in ax.patches if type(p).__name__ == "Rectangle"]
    assert len(bars) == 3  # one scenario, three controllers
    for bar, c in zip(bars, labels, strict=True):
        rate = 100.0 * trials.loc[trials["controller"] == c, "success"].mean()
        assert bar.get_height() == pytest.approx(rate)
    assert ax.get_ylim() == (0.0, 109.0)


def test_position_error_cdfs_end_at_one_and_hold_every_saved_step(nav_study, nav_drawn):
    ax = nav_drawn["position_error_cdf.png"].axes[0]
    steps = pd.read_parquet(nav_study / "steps.parquet")
    curves = [ln for ln in ax.lines if ": p50 " in ln.get_label()]
    assert [ln.get_label().split(":")[0] for ln in curves] == ["smf_mpc", "ukf_mpc", "r_mpc"]
    for ln in curves:
        c = ln.get_label().split(":")[0]
        sel = steps[steps["controller"] == c]
        err = np.hypot(sel["est_px"] - sel["true_px"], sel["est_py"] - sel["true_py"])
        np.testing.assert_allclose(ln.get_xdata(), np.sort(err.to_numpy()))
        y = np.asarray(ln.get_ydata())
        assert y[-1] == 1.0 and (np.diff(y) > 0).all()


def test_noise_pdf_panels_draw_a_density_and_its_gaussian(nav_drawn):
    fig = nav_drawn["noise_pdfs.png"]
    assert len(fig.axes) == 2  # one scenario: linear and log panel
    for ax in fig.axes:
        solid = [ln for ln in ax.lines if len(ln.get_xdata()) > 2]
        assert len(solid) == 2
        for ln in solid:  # both curves are densities: they integrate to about 1
            x, y = np.asarray(ln.get_xdata()), np.asarray(ln.get_ydata())
            assert integrate.trapezoid(y, x) == pytest.approx(1.0, abs=0.02)
        assert "Gaussian of equal variance" in solid[1].get_label()
    assert fig.axes[1].get_yscale() == "log"


def test_filter_figures_draw_one_panel_per_noise_with_smf_and_ukf(filter_study, filter_drawn):
    steps = pd.read_parquet(filter_study / "filter_steps.parquet")
    noises = ["gaussian", "uniform", "mixed"]
    cdf = filter_drawn["position_error_cdf.png"]
    assert [ax.get_title().split(" noise")[0] for ax in cdf.axes] == noises
    for ax, noise in zip(cdf.axes, noises, strict=True):
        curves = [ln for ln in ax.lines if ": p50 " in ln.get_label()]
        assert [ln.get_label().split(":")[0] for ln in curves] == ["SMF", "UKF"]
        n = len(steps[(steps["noise"] == noise) & (steps["filter"] == "smf")])
        assert all(len(ln.get_xdata()) == n for ln in curves)
    traj = filter_drawn["filter_trajectory.png"]
    labels = {ln.get_label() for ax in traj.axes for ln in ax.lines}
    assert any("SMF" in lab for lab in labels) and any("UKF" in lab for lab in labels)


def test_plot_writes_checksums_of_its_figures_into_meta(nav_study):
    paths = plot(nav_study)
    files = json.loads((nav_study / "meta.json").read_text())["files"]
    for p in paths:
        assert files[f"plots/{p.name}"] == sha256_file(p)


def test_a_corrupt_sibling_is_skipped_and_named_in_one_line(nav_study, tmp_path):
    from typer.testing import CliRunner

    from smfbench.cli import app

    shutil.copytree(nav_study, tmp_path / "mixed")
    bad = tmp_path / "broken"
    shutil.copytree(nav_study, bad)
    (bad / "trials.parquet").write_bytes(b"not parquet")
    res = CliRunner().invoke(app, ["plot", str(tmp_path / "mixed"), "-o", str(tmp_path / "f")])
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.output.splitlines() if "skipped" in ln]
    assert len(lines) == 1 and "broken" in lines[0] and "trials.parquet" in lines[0]
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == sorted(NAV_FIGURES)
    assert "Traceback" not in res.output
