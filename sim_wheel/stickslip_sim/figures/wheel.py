"""Plots of the paper's preliminary simulation (Figs. 7, 8) and of traces (matplotlib Agg)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _cols(rows: Sequence[Sequence[Any]], columns: Sequence[str]) -> dict[str, np.ndarray]:
    arr = np.array([[np.nan if v is None else float(v) for v in r] for r in rows], dtype=float)
    return {c: arr[:, i] for i, c in enumerate(columns)}


#: Image formats the figures are written in, by suffix.
FIGURE_SUFFIXES = (".png", ".svg", ".pdf")


def figure_format(path: Path) -> str:
    """png / svg / pdf from the suffix of ``path``; ValueError (one line) otherwise."""
    sfx = Path(path).suffix.lower()
    if sfx not in FIGURE_SUFFIXES:
        raise ValueError(f"{Path(path).name}: cannot tell the image format; name it "
                         f"{', '.join(FIGURE_SUFFIXES)}")
    return sfx[1:]


def _save(fig: Any, path: Path) -> None:
    """Write atomically in the format of the suffix (PNG, SVG, PDF)."""
    path = Path(path)
    from stickslip_fw.runtime.files import write_via

    try:
        fmt = figure_format(path)
        write_via(path, lambda tmp: fig.savefig(tmp, dpi=110, format=fmt), force=True)
    finally:
        _plt().close(fig)


def plot_wheel_trace(rows: Sequence[Sequence[Any]], columns: Sequence[str], path: Path,
                     title: str = "") -> None:
    """Traction vs mu_s N / mu_k N, slip speed, torque and ramp state of a sim trace."""
    plt = _plt()
    c = _cols(rows, columns)
    t = c["t"]
    fig, ax = plt.subplots(4, 1, sharex=True, figsize=(10, 9))
    ax[0].plot(t, c["mu_s_n"], "r--", lw=1, label=r"$\mu_s N$")
    ax[0].plot(t, c["mu_k_n"], "b--", lw=1, label=r"$\mu_k N$")
    ax[0].plot(t, c["traction"], "k", lw=0.8, label="traction T")
    ax[0].set_ylabel("force [N]")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(t, 1000 * c["slip_velocity"], "g", lw=0.8)
    ax[1].set_ylabel("slip speed [mm/s]")
    ax[2].plot(t, c["torque"], "m", lw=0.8)
    ax[2].set_ylabel("torque [Nm]")
    ax[3].plot(t, c["alpha_hat"], "c", lw=0.6, label=r"$\hat\alpha$")
    ax[3].set_ylabel(r"$\hat\alpha$ [rad/s$^2$]")
    if np.isfinite(c["state"]).any() and np.nanmax(c["state"]) > 0:
        a2 = ax[3].twinx()
        a2.step(t, c["state"], "k", lw=0.6, where="post")
        a2.set_ylabel("state")
        a2.set_yticks([2, 3])
    ax[3].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)


def plot_fig7(results: dict[str, Any], path: Path, J: float) -> None:
    """Fig. 7: traction following mu_s N(t), mu_k N(t) and slip speed, both controllers."""
    plt = _plt()
    fig, ax = plt.subplots(2, 2, sharex=True, figsize=(12, 7))
    for j, (name, res) in enumerate(results.items()):
        c = _cols(res.rows, res.columns)
        t = c["t"]
        ax[0, j].plot(t, c["mu_s_n"], "r--", lw=1, label=r"$\mu_s N(t)$")
        ax[0, j].plot(t, c["mu_k_n"], "b--", lw=1, label=r"$\mu_k N(t)$")
        ax[0, j].plot(t, c["traction"], "k", lw=0.7, label="traction")
        ax[0, j].set_title(f"{name} control (J = {J:g} kg m$^2$)")
        ax[0, j].set_ylabel("force [N]")
        ax[0, j].legend(loc="upper right", fontsize=8)
        ax[1, j].plot(t, 1000 * c["slip_velocity"], "g", lw=0.7)
        ax[1, j].set_ylabel("slip speed [mm/s]")
        ax[1, j].set_xlabel("t [s]")
    fig.tight_layout()
    _save(fig, path)


def fig8_grid(scn: Any, tp: Any, n: int, lo: float = 0.2, hi: float = 0.9,
              progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Slip distance of traction control over a (mu_s, mu_k) grid (lockstep runs)."""
    from dataclasses import replace

    from stickslip_sim.harness.lockstep import run_wheel
    from stickslip_sim.plants.friction import FrictionParams

    mus = np.linspace(lo, hi, n)
    slip = np.zeros((n, n))
    done = 0
    for i, ms in enumerate(mus):
        for j, mk in enumerate(mus):
            s = replace(scn, friction=FrictionParams(mu_s=float(ms), mu_k=float(mk),
                                                     v_s=scn.friction.v_s, v_k=scn.friction.v_k))
            res = run_wheel("traction", s, tp)
            slip[i, j] = next(iter(res.metrics.values())).slip_distance
            done += 1
            if progress is not None:
                progress(done, n * n)
    return {"mu": mus.tolist(), "slip_distance": slip.tolist(), "duration": scn.duration,
            "N": scn.normal.N0}


def plot_fig8(data: dict[str, Any], path: Path) -> None:
    """Fig. 8: slip distance over mu_s (rows) x mu_k (columns)."""
    plt = _plt()
    mu = np.array(data["mu"])
    z_m = np.array(data["slip_distance"])
    # metres from 1 m up (the old mm axis read 17,500), millimetres below
    scale, unit = (1.0, "m") if np.nanmax(z_m) >= 1.0 else (1000.0, "mm")
    z = scale * z_m
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    K, S = np.meshgrid(mu, mu)
    ax.plot_surface(S, K, z, cmap="viridis", linewidth=0.3, edgecolor="k")
    ax.set_xlabel(r"$\mu_s$")
    ax.set_ylabel(r"$\mu_k$")
    ax.set_zlabel(f"slip distance [{unit}]")
    ax.zaxis.get_major_formatter().set_useOffset(False)
    ax2 = fig.add_subplot(1, 2, 2)
    im = ax2.pcolormesh(mu, mu, z, shading="nearest", cmap="viridis")
    ax2.plot([mu[0], mu[-1]], [mu[0], mu[-1]], "w--", lw=1)
    ax2.set_xlabel(r"$\mu_k$")
    ax2.set_ylabel(r"$\mu_s$")
    ax2.set_title(r"above the dashed line $\mu_s > \mu_k$")
    fig.colorbar(im, ax=ax2, label=f"slip distance [{unit}]")
    fig.suptitle(f"Traction control slip distance, N = {data['N']:g} N, "
                 f"{data['duration']:g} s runs")
    fig.tight_layout()
    _save(fig, path)


def plot_jsweep(out: dict[float, dict[str, dict[str, float]]], path: Path) -> None:
    """Slip distance and contact work vs J for both controllers."""
    plt = _plt()
    js = sorted(out)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for name, style in (("velocity", "o-"), ("traction", "s-")):
        ax[0].plot(js, [out[j][name]["slip_distance"] for j in js], style, label=name)
        ax[1].plot(js, [out[j][name]["contact_work"] for j in js], style, label=name)
    for a, lab in zip(ax, ("slip distance [m]", "contact work [J]"), strict=True):
        a.set_xscale("log")
        a.set_xlabel(r"J [kg m$^2$]")
        a.set_ylabel(lab)
        a.legend()
    ax[0].set_title("slip distance")
    ax[1].set_title("contact work (dissipated)")
    fig.suptitle("Velocity vs traction control over the wheel inertia J")
    fig.tight_layout()
    _save(fig, path)
