"""Every plot says what it shows (finding 7): on every axes x and y labels
with a unit in brackets, a legend where several labelled series are drawn,
and a title; an experiment's title names the paper's figure it compares
with. The run-folder plots are drawn from short `camnet sim` runs, the
experiment plots from small made-up results; each figure is caught at
`save` and checked by `plots.unlabelled`."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from camnet import registry
from camnet.runtime import plots
from camnet.runtime.config import shipped_config
from camnet.runtime.plots import plt, unlabelled
from camnet.sim import run_sim

pytestmark = pytest.mark.long  # 24 plots drawn: in make test-long (make test's five-minute budget)

PAPER_FIGURE = re.compile(r"Figs?\. \d+|§|no counterpart figure")


@pytest.fixture
def drawn(monkeypatch):
    """The figures handed to `save`, kept open to be checked (no PNG written)."""
    figs: list[Any] = []

    def keep(fig: Any, out: Path) -> Path:
        figs.append(fig)
        return out

    monkeypatch.setattr(plots, "save", keep)
    yield figs
    for fig in figs:
        plt.close(fig)


def legend_texts(fig: Any) -> list[str]:
    """Every legend's entries and title."""
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    return [t.get_text() for legend in legends for t in [legend.get_title(), *legend.get_texts()]]


def off_the_figure(fig: Any) -> list[str]:
    """The titles, axis labels and legends that run past the figure's edge
    (a long title is cut off in the PNG, not wrapped)."""
    fig.draw_without_rendering()  # the layout, without the pixels
    renderer, box = fig.canvas.get_renderer(), fig.bbox
    artists = [*fig.texts, *(a for ax in fig.axes for a in (ax.title, ax.xaxis.label, ax.yaxis.label, ax.get_legend())
                             if a is not None and (not hasattr(a, "get_text") or a.get_text()))]
    out = []
    for a in artists:
        e = a.get_window_extent(renderer)
        if e.x0 < box.x0 - 1 or e.x1 > box.x1 + 1 or e.y0 < box.y0 - 1 or e.y1 > box.y1 + 1:
            out.append(a.get_text() if hasattr(a, "get_text") else "a legend")
    return out


def titles(fig: Any) -> str:
    return " | ".join([fig.get_suptitle(), *(ax.get_title() for ax in fig.axes)])


# --- the checker itself ------------------------------------------------------------


def test_the_checker_names_what_a_bare_figure_lacks():
    fig, ax = plt.subplots()
    ax.plot([0, 1], label="a")
    ax.plot([1, 0], label="b")
    ax.set_xlabel("time")
    assert unlabelled(fig) == ["axes 0 (untitled): x label 'time' has no [unit]", "axes 0 (untitled): no y label",
                               "axes 0 (untitled): no title",
                               "axes 0 (untitled): 2 labelled series (a, b, ...) and no legend"]
    ax.set_xlabel("time [s]")
    ax.set_ylabel("beta [%]")
    ax.set_title("t")
    ax.legend()
    assert unlabelled(fig) == []
    plt.close(fig)


def test_the_checker_takes_a_shared_axis_named_ticks_and_a_colourbar():
    """A column's shared x is labelled once; ticks that name categories need
    no unit; a colourbar's label needs one."""
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True)
    fig.suptitle("both")
    for ax in (top, bottom):
        ax.plot([0, 1])
        ax.set_ylabel("y [m]")
    bottom.set_xlabel("x [m]")
    assert unlabelled(fig) == []
    bottom.set_yticks([0, 1], ["r1", "r2"])
    bottom.set_ylabel("tracker")
    assert unlabelled(fig) == []
    image = top.imshow(np.eye(2))
    bar = fig.colorbar(image, ax=top)
    assert unlabelled(fig) == ["axes 2 (both): colourbar label '' has no [unit]"]
    bar.set_label("density [1/m^2]")
    assert unlabelled(fig) == []
    plt.close(fig)


# --- the run folders' plots ----------------------------------------------------------


def sim_and_draw(tmp_path: Path, config: str, overrides: dict[str, Any], drawn: list[Any]) -> Any:
    """A short camnet sim of a shipped config, reported (printed and drawn); its one figure."""
    run_sim(registry.load_config(shipped_config(config), overrides), runs_root=tmp_path)
    assert len(drawn) == 1
    assert off_the_figure(drawn[0]) == []
    return drawn[0]


def test_tracking_png_is_labelled_and_marks_a_killed_tracker(tmp_path, drawn):
    """r2 is killed at 0.4 s; the world drops it when its lease (1 s) and the
    world's grace (1.5 s) have run out, at the next 0.2 s step."""
    fig = sim_and_draw(tmp_path, "tracking_team.toml", {"run.duration_s": 3.2, "events": [
        {"t_s": 0.4, "action": "kill", "robot": "r2"}]}, drawn)
    assert unlabelled(fig) == []
    assert {"r2 killed (t = 0.4 s)", "r2 left the world (t = 3.0 s)"} <= set(legend_texts(fig))


def test_stereo_png_and_table_carry_units(tmp_path, drawn, capsys):
    fig = sim_and_draw(tmp_path, "stereo_team.toml", {"run.duration_s": 0.5}, drawn)
    assert unlabelled(fig) == []
    assert fig.axes[0].get_xlabel() == "x [b]" and "[b^2]" in fig.axes[2].get_ylabel()
    header = next(line for line in capsys.readouterr().out.splitlines() if line.lstrip().startswith("camera"))
    assert all(unit in header for unit in ("error [b]", "trace [b^2]", "NEES [-]", "travel [b]")), header


def test_coverage_png_is_labelled(tmp_path, drawn):
    fig = sim_and_draw(tmp_path, "indoor_coverage.toml", {"run.duration_s": 3.0, "events": [
        {"t_s": 1.5, "action": "remove", "robot": "r3"}]}, drawn)
    assert unlabelled(fig) == []


# --- the experiments' plots, from made-up results ----------------------------------------


def coverage(name: str) -> Callable[[Path], None]:
    def draw(out: Path) -> None:
        from camnet.scenarios.coverage.experiments import SETUPS, plot_experiment, summarize

        exp = SETUPS[name]
        per_trial = removal_trials()
        plot_experiment(exp, per_trial, summarize(exp, "sim", True, per_trial), out)

    return draw


def removal_trials() -> list[dict[str, Any]]:
    """Two trials of three stages, H falling in each and rising at each removal."""
    t = np.linspace(0.0, 60.0, 121)
    per_trial = []
    for k in range(2):
        H = 1e-5 * (1.0 + 0.1 * k + np.exp(-(t % 20.0) / 5.0) + t / 60.0)
        cuts = [(0.0, 19.5, 3), (20.0, 39.5, 2), (40.0, 60.0, 1)]
        stages = [{"stage": i + 1, "t_start_s": a, "t_end_s": b, "n_robots": n, "covered_fraction": 0.5,
                   "H_start": float(np.interp(a, t, H)), "H_end": float(np.interp(b, t, H))}
                  for i, (a, b, n) in enumerate(cuts)]
        per_trial.append({"trial": k, "stages": stages, "H": list(zip(t, H))})
    return per_trial


def nbv_runs(methods: tuple[str, ...], images: int) -> dict[str, list[Any]]:
    from camnet.scenarios.stereo.single import NbvRun

    runs: dict[str, list[Any]] = {}
    for k, m in enumerate(methods):
        runs[m] = []
        for s in range(2):
            falls = np.geomspace(1.0, 0.01 * (k + 1), images) * (1 + 0.1 * s)
            runs[m].append(NbvRun(m, error=list(falls), trace=list(falls**2),
                                  poses=[np.array([-1.5 + 0.1 * i, 0.02 * i * k, 0.0]) for i in range(images)]))
    return runs


def nbv(name: str) -> Callable[[Path], None]:
    def draw(out: Path) -> None:
        from camnet.agents.stereo.agent import METHODS
        from camnet.scenarios.stereo.experiments import SETUPS, plot

        plot(SETUPS[name], nbv_runs(METHODS, 20), out)

    return draw


def nbv_grid(out: Path) -> None:
    from camnet.scenarios.stereo.experiments import GRID_METHODS, plot_grid

    plot_grid(nbv_runs(GRID_METHODS, 10), out)


def nbv_noise(out: Path) -> None:
    from camnet.scenarios.stereo.experiments import plot_noise

    rng = np.random.default_rng(0)
    nees = {"raw pixels, Q_uc": list(20 * rng.chisquare(3, 10)),  # inconsistent: NEES far above 3
            "corrected pixels, learned Q": list(rng.chisquare(3, 10))}
    plot_noise(rng.normal(0.5, 1, (50, 3)), rng.normal(0, 1, (50, 3)), nees, out)


def nbv_team(out: Path) -> None:
    from camnet.scenarios.stereo.experiments import TEAM_ARMS, TEAM_SERIES, plot_team

    falls = list(np.geomspace(1.0, 0.01, 15))
    plot_team({arm: [dict.fromkeys(TEAM_SERIES, falls)] * 2 for arm in TEAM_ARMS}, out)


def visibility(name: str) -> Callable[[Path], None]:
    def draw(out: Path) -> None:
        from camnet.scenarios.tracking.experiments import METHODS, SWEEPS, plot_sweep
        from camnet.scenarios.tracking.single import TrackingParams, TrackingRun, run_tracking

        sw = SWEEPS[name]
        values = sw.quick_values
        if not sw.setting:  # one short run of each method
            results = {m: {values[0]: [run_tracking(TrackingParams(steps=20), m, 0)]} for m in METHODS}
        else:
            results = {m: {v: [TrackingRun(m, detected=[True] * (8 + s) + [False] * (4 - s)) for s in range(3)]
                           for v in values} for m in METHODS}
        plot_sweep(sw, values, results, out)

    return draw


def visibility_team(out: Path) -> None:
    from camnet.scenarios.tracking.experiments import TEAM_ARMS, plot_team
    from camnet.scenarios.tracking.single import TrackingParams

    plot_team({arm: [{"team_beta_pct": 60.0 + 10 * k + s} for s in range(3)] for k, arm in enumerate(TEAM_ARMS)},
              TrackingParams(), out)


def mesh_propagation(out: Path) -> None:
    from camnet.mesh.links import LinkParams
    from camnet.scenarios.coverage.propagation import METHODS, layout, propagate
    from camnet.scenarios.coverage.propagation_experiment import case_row, plot

    team, case, reach = layout("line", 5, 40.0, 1), {"n": 5, "topology": "line", "motion": "static",
                                                     "link": "none", "methods": {}}, {}
    for m in METHODS:
        r = propagate(team, m, slot_len=3, entry_airtime_s=1 / 60, link=LinkParams(range_m=40.0), duration_s=12.0,
                      seed=1, sample_s=0.1, warmup_s=3.0)
        case["methods"][m], reach[(5, "line", "static", "none", m)] = case_row(r), r.reach_s
    frame_s = {m: {"5": case["methods"][m]["frame_s"]} for m in METHODS}
    stages = [{"n_robots": k, "t_start_s": 10.0 * i, "H_end": 3.0 - i, "H_settled": 3.0 - i}
              for i, k in enumerate((5, 3, 1))]
    coverage = {"config": "outdoor_coverage.toml",
                "methods": {m: {"frame_s": 0.25, "stages": stages, "H": [(0.0, 5.0), (10.0, 3.0)]} for m in METHODS}}
    plot(out, [case], {"frame_s": frame_s, "coverage": coverage}, reach)


def nbv_readings(out: Path) -> None:
    from camnet.agents.stereo.agent import METHODS
    from camnet.scenarios.stereo.readings import READINGS, plot

    plot({label: nbv_runs(METHODS, 20) for label in list(READINGS)[:3]}, out)


def visibility_readings(out: Path) -> None:
    from camnet.scenarios.tracking.readings import LOSSES, READINGS, plot

    def reading(k: int) -> dict[str, Any]:
        beta = {"visibility": {"mean": 30.0 + k, "std": 5.0}, "potential": {"mean": 10.0 + k, "std": 3.0}}
        steps = {"visibility_loss_steps": [20 + k, None, 40], "potential_loss_steps": [10, 12 + k, 14]}
        return {"beta_pct": beta, "losses": {sense: steps for sense in LOSSES}}

    plot({"steps": 300, "seeds": [0, 1, 2], "readings": {label: reading(k) for k, label in enumerate(READINGS)}},
         out)


EXPERIMENT_PLOTS = {
    "mesh-propagation": mesh_propagation,
    **{name: coverage(name) for name in ("coverage-corner-cameras", "coverage-nonconvex-5", "coverage-heterogeneous",
                                         "coverage-indoor-removal", "coverage-outdoor-removal")},
    "nbv-static": nbv("nbv-static"), "nbv-mobile": nbv("nbv-mobile"), "nbv-static-2d": nbv("nbv-static-2d"),
    "nbv-grid-heuristic": nbv_grid, "nbv-noise-model": nbv_noise, "nbv-team": nbv_team,
    "visibility-single": visibility("visibility-single"), "visibility-aperture": visibility("visibility-aperture"),
    "visibility-radius": visibility("visibility-radius"), "visibility-team": visibility_team,
    "nbv-readings": nbv_readings, "visibility-readings": visibility_readings,
}


@pytest.mark.parametrize("name", EXPERIMENT_PLOTS)
def test_experiment_plot_is_labelled_and_names_the_papers_figure(name, drawn, tmp_path):
    EXPERIMENT_PLOTS[name](tmp_path)
    assert len(drawn) == (4 if name == "mesh-propagation" else 1)  # its ages, reach times, frames and coverage
    for fig in drawn:
        assert unlabelled(fig) == []
        assert off_the_figure(fig) == []
        assert PAPER_FIGURE.search(titles(fig)), titles(fig)


@pytest.mark.parametrize("name", ["visibility-aperture", "visibility-radius", "visibility-team"])
def test_visibility_error_bars_say_they_are_one_sample_std(name, drawn, tmp_path):
    EXPERIMENT_PLOTS[name](tmp_path)
    ax = drawn[0].axes[0]
    said = " ".join([ax.get_ylabel(), ax.get_title(), *legend_texts(drawn[0])])
    assert "sample std" in said or "sample standard deviation" in said, said


def test_every_experiment_is_drawn_here():
    """A new experiment gets its plot checked here too."""
    assert set(registry.experiments()) == set(EXPERIMENT_PLOTS)
