"""Plots of traces and bus logs: distinguishable wheels, no empty panels, traction against the
friction band where the plant truth is known, titles and units, format by suffix."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib
import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_sim.figures import log as plotlog
from stickslip_sim.figures import wheel as figures


@pytest.fixture(autouse=True)
def _svg_text() -> object:
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # text stays text in the SVG
        yield


def _data(kind: str, wheels: tuple[int, ...], n: int = 50, band: bool = False,
          same: bool = True) -> dict[str, list[float]]:
    d: dict[str, list[float]] = {k: [] for k in ("t", "wheel", "omega", "alpha_hat", "state",
                                                   "torque", "slip")}
    if band:
        d.update({"traction": [], "mu_s_n": [], "mu_k_n": []})
    for k in range(n):
        for w in wheels:
            off = 0.0 if same else 0.1 * w
            d["t"].append(0.01 * k)
            d["wheel"].append(float(w))
            d["omega"].append(0.01 * k + off)
            d["torque"].append(0.05 * k + off)
            if kind == "velocity":
                d["alpha_hat"].append(0.0)
                d["state"].append(math.nan)
            else:
                d["alpha_hat"].append(math.sin(k / 5))
                d["state"].append(3.0 if k < 30 else 2.0)
            d["slip"].append(0.0)
            if band:
                d["traction"].append(k * 1.0)
                d["mu_s_n"].append(70.0)
                d["mu_k_n"].append(50.0)
    return d


def test_no_empty_panels_for_pid_only_runs(tmp_path: Path) -> None:
    out = tmp_path / "velocity.svg"
    plotlog.plot_trace(_data("velocity", (1, 4), same=False), out, title="velocity control")
    svg = out.read_text()
    assert "torque [Nm]" in svg and "omega [rad/s]" in svg
    assert ">alpha_hat [rad/s^2]<" not in svg and ">ramp state<" not in svg
    assert "no alpha_hat or ramp state: PID wheels only" in svg


def test_identical_wheels_are_distinguishable(tmp_path: Path) -> None:
    out = tmp_path / "t.svg"
    drawn = plotlog.plot_trace(_data("traction", (2, 3, 5, 6)), out)
    assert drawn == [2, 3, 5, 6]
    svg = out.read_text()
    assert "wheels 2, 3, 5, 6 (identical)" in svg and "wheel 2<" not in svg
    out2 = tmp_path / "u.svg"
    plotlog.plot_trace(_data("traction", (2, 3), same=False), out2)
    svg2 = out2.read_text()
    assert "wheel 2" in svg2 and "wheel 3" in svg2
    assert "stroke-dasharray" in svg2  # the second wheel has its own line style


def test_traction_against_the_band_when_the_plant_truth_is_known(tmp_path: Path) -> None:
    out = tmp_path / "sim.svg"
    plotlog.plot_trace(_data("traction", (2,), band=True), out)
    svg = out.read_text()
    assert "traction T [N]" in svg and "[mu_k N, mu_s N]" in svg


@pytest.mark.parametrize(("suffix", "magic"), [(".png", b"\x89PNG"), (".svg", b"<?xml"),
                                               (".pdf", b"%PDF")])
def test_format_by_suffix(tmp_path: Path, suffix: str, magic: bytes) -> None:
    trace = tmp_path / "tr.csv"
    r = CliRunner().invoke(cli, ["sim", "wheel", "--duration", "0.3", "--out", str(trace),
                                 "--plot", str(tmp_path / f"w{suffix}")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / f"w{suffix}").read_bytes().startswith(magic)
    r = CliRunner().invoke(cli, ["plot", str(trace), "--out", str(tmp_path / f"p{suffix}")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / f"p{suffix}").read_bytes().startswith(magic)


def test_unknown_image_suffix_is_refused_before_work(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["sim", "fig8", "--grid", "2", "--plot",
                                 str(tmp_path / "f.txt")])
    assert r.exit_code == 2 and "name it .png, .svg, .pdf" in r.output
    with pytest.raises(plotlog.PlotError):
        plotlog.plot_trace(_data("traction", (2,)), tmp_path / "x.jpg")


def test_fig8_units_and_jsweep_title(tmp_path: Path) -> None:
    data = {"mu": [0.2, 0.9], "slip_distance": [[17.5, 3.0], [1.0, 0.2]], "duration": 10.0,
            "N": 100.0}
    figures.plot_fig8(data, tmp_path / "f8.svg")
    svg = (tmp_path / "f8.svg").read_text()
    assert "slip distance [m]" in svg and "17500" not in svg and "17,500" not in svg
    small = {**data, "slip_distance": [[0.0175, 0.003], [0.001, 0.0002]]}
    figures.plot_fig8(small, tmp_path / "f8b.svg")
    assert "slip distance [mm]" in (tmp_path / "f8b.svg").read_text()
    res = {j: {c: {"slip_distance": 0.1 * j, "contact_work": 2.0 * j} for c in
               ("velocity", "traction")} for j in (0.02, 0.06)}
    figures.plot_jsweep(res, tmp_path / "j.svg")
    assert "over the wheel inertia J" in (tmp_path / "j.svg").read_text()
