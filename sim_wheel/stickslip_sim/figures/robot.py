"""Figures of the robot on the stairs (matplotlib Agg): poses, snapshots (Fig. 12), animation,
the climb's time series and the kinematic incompatibility (Fig. 11).

Traces are the lockstep stairs traces (:func:`stickslip_sim.stairs.scenario.run_stairs`):
one row per drive node per tick with the robot columns ``body_x, body_z`` [m] (rear axle,
world), ``body_pitch`` [rad] (nose up +) and ``linkage`` [rad] (rocker a from its start
angle, counter-clockwise +). Rows may hold floats, None or strings (a trace CSV read back).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ROBOT_COLUMNS",
    "FigureError",
    "animate",
    "has_robot_columns",
    "plot_climb",
    "plot_fig11",
    "robot_pose",
    "snapshots",
]

Vec = tuple[float, float]
ROBOT_COLUMNS = ("t", "wheel", "body_x", "body_z", "body_pitch", "linkage")
STATIC_SUFFIXES = (".png", ".svg", ".pdf")
ANIM_SUFFIXES = (".gif", ".mp4")
PLANAR = (1, 2, 3)  # front, middle, rear (4..6 mirror them)
_WHEEL_NAME = {1: "w1 front", 2: "w2 middle", 3: "w3 rear"}
_WHEEL_STYLE = {1: ("C0", "-"), 2: ("C1", "--"), 3: ("C2", ":")}


class FigureError(ValueError):
    """Cannot draw this (missing columns, empty run, unknown output format); one line."""


# --------------------------------------------------------------------------------------------
# helpers


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _f(v: Any) -> float:
    if v is None or v == "":
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        raise FigureError(f"not a number in the trace: {v!r}") from None


def _table(columns: Sequence[str], rows: Sequence[Sequence[Any]],
           need: Sequence[str] = ()) -> dict[str, np.ndarray]:
    """Columns as float arrays (None / '' -> NaN); FigureError if ``need`` is missing or empty."""
    missing = [c for c in need if c not in columns]
    if missing:
        raise FigureError(f"trace lacks columns {', '.join(missing)}")
    if not rows:
        raise FigureError("trace has no rows")
    arr = np.array([[_f(v) for v in r] for r in rows], dtype=float)
    if arr.ndim != 2 or arr.shape[1] != len(columns):
        raise FigureError(f"trace rows do not match its {len(columns)} columns")
    return {c: arr[:, i] for i, c in enumerate(columns)}


def _ticks(c: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One row per tick (the first drive node's rows; the robot columns are per tick)."""
    w = c["wheel"]
    first = np.nanmin(w)
    sel = w == first
    return {k: v[sel] for k, v in c.items()}


def _check_suffix(path: Path, allowed: Sequence[str]) -> str:
    sfx = path.suffix.lower()
    if sfx not in allowed:
        raise FigureError(f"{path.name}: cannot tell the format; name it "
                          f"{', '.join(allowed[:-1])} or {allowed[-1]}")
    return sfx


def _save(fig: Any, path: Path, dpi: int = 110) -> None:
    """Save by suffix (png, svg, pdf), atomically."""
    path = Path(path)
    sfx = _check_suffix(path, STATIC_SUFFIXES)
    from stickslip_fw.runtime.files import write_via

    try:
        write_via(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=sfx[1:],
                                                bbox_inches="tight"), force=True)
    finally:
        _plt().close(fig)


# --------------------------------------------------------------------------------------------
# pose


def robot_pose(g: Any, body_x: float, body_z: float, pitch: float,
               linkage: float) -> dict[str, Any]:
    """World-frame parts [m] of the robot ``g`` (a RobotGeometry) in one pose, read from the
    compiled MuJoCo model (:mod:`stickslip_sim.stairs.drawing`: the colliders as simulated).

    ``body_x, body_z`` [m]: world position of the chassis origin (rear axle); ``pitch`` [rad]:
    chassis rotation, nose up (counter-clockwise) +; ``linkage`` [rad]: rocker a from
    ``g.rocker_a_angle``. Keys: ``colliders`` [(body, geom, outline k x 2)], ``rocker_a``
    [A, C], ``rocker_b`` [B, D] (a tendon, no collider), ``bogie`` [C, D], ``A, B, C, D``
    (pins), ``wheels`` {"w1", "w2", "w3": centre}, ``r`` [m].
    """
    from stickslip_sim.stairs.drawing import model_pose

    mp = model_pose(g)
    p = mp.parts(mp.qpos(float(body_x), float(body_z), float(pitch), float(linkage)))
    p["rocker_a"] = [p["A"], p["C"]]
    p["bogie"] = [p["C"], p["D"]]
    return p


def has_robot_columns(columns: Sequence[str]) -> bool:
    """Whether a trace carries the robot pose (body_x, body_z, body_pitch, linkage)."""
    return set(ROBOT_COLUMNS) <= set(columns)


def _poses(c: dict[str, np.ndarray], g: Any) -> list[dict[str, Any]]:
    return [robot_pose(g, x, z, p, lk) for x, z, p, lk in
            zip(c["body_x"], c["body_z"], c["body_pitch"], c["linkage"], strict=True)]


def _draw_stairs(ax: Any, s: Any) -> None:
    """The stairs surface [m], ground shaded below it."""
    pts = np.array(s.polyline())
    lo = min(-0.05, float(pts[:, 1].min()) - 0.05)
    ax.fill_between(pts[:, 0], pts[:, 1], lo, color="0.85", lw=0, zorder=0)
    ax.plot(pts[:, 0], pts[:, 1], color="0.3", lw=1.2, zorder=1)


def _bounds(poses: Sequence[dict[str, Any]], s: Any, margin: float = 0.08
            ) -> tuple[float, float, float, float]:
    xs: list[float] = []
    zs: list[float] = []
    for p in poses:
        for _b, _g, poly in p["colliders"]:
            xs += list(poly[:, 0])
            zs += list(poly[:, 1])
        for c in p["wheels"].values():
            xs.append(c[0])
            zs.append(c[1])
    r = poses[0]["r"] if poses else 0.06
    pts = s.polyline()
    zs += [min(q[1] for q in pts)]
    return (min(xs) - r - margin, max(xs) + r + margin, min(zs) - r - margin,
            max(zs) + r + margin)


def _draw_pose(ax: Any, p: dict[str, Any], color: Any, alpha: float = 1.0, lw: float = 1.5,
               label: str | None = None) -> list[Any]:
    """The colliders (filled outlines), rocker b (a line), the pins and the wheels; returns
    the artists in that order (polygons, the rocker b line, the pins, the circles)."""
    from matplotlib.patches import Circle, Polygon

    arts: list[Any] = []
    for k, (_b, _g, poly) in enumerate(p["colliders"]):
        pg = Polygon(poly, closed=True, fc=color, ec=color, alpha=0.25 * alpha, lw=lw * 0.6,
                     zorder=3, label=label if k == 0 else None)
        ax.add_patch(pg)
        arts.append(pg)
    q = np.array(p["rocker_b"])
    arts += ax.plot(q[:, 0], q[:, 1], color=color, alpha=alpha, lw=lw, zorder=3)
    pins = np.array([p["A"], p["B"], p["C"], p["D"]])
    arts += ax.plot(pins[:, 0], pins[:, 1], "o", ms=3, color=color, alpha=alpha, zorder=4)
    for c in p["wheels"].values():
        circ = Circle(c, p["r"], fill=False, ec=color, alpha=alpha, lw=lw, zorder=2)
        ax.add_patch(circ)
        arts.append(circ)
    return arts


# --------------------------------------------------------------------------------------------
# snapshots (Fig. 12)


def snapshots(columns: Sequence[str], rows: Sequence[Sequence[Any]], g: Any, s: Any,
              path: str | Path, n: int = 6, title: str | None = None,
              layout: str = "multiples") -> list[float]:
    """Fig. 12: the stairs and the robot at ``n`` instants evenly spread over the run (x, z
    [m], equal aspect): ``layout="multiples"`` one panel per instant stacked, ``"overlay"``
    all on one axes with increasing opacity. Format by suffix (png, svg, pdf). Returns the
    times [s] drawn."""
    path = Path(path)
    _check_suffix(path, STATIC_SUFFIXES)
    if n < 1:
        raise FigureError(f"n: must be >= 1, got {n}")
    if layout not in ("multiples", "overlay"):
        raise FigureError(f"layout: must be 'multiples' or 'overlay', got {layout!r}")
    c = _ticks(_table(columns, rows, ROBOT_COLUMNS))
    t = c["t"]
    idx = np.unique(np.linspace(0, len(t) - 1, n).round().astype(int))
    poses = [robot_pose(g, c["body_x"][i], c["body_z"][i], c["body_pitch"][i], c["linkage"][i])
             for i in idx]
    plt = _plt()
    cmap = plt.get_cmap("viridis")
    k = len(idx)
    x0, x1, z0, z1 = _bounds(poses, s, margin=0.08 if layout == "overlay" else 0.02)
    head = (title if title is not None else
            f"Robot on the stairs, {k} snapshots over {t[-1] - t[0]:.2f} s (cf. Fig. 12)")
    if layout == "overlay":
        fig, ax = plt.subplots(figsize=(11, 4.5))
        _draw_stairs(ax, s)
        for j, (i, p) in enumerate(zip(idx, poses, strict=True)):
            f = j / max(k - 1, 1)
            _draw_pose(ax, p, cmap(0.85 * f), alpha=0.3 + 0.7 * f, label=f"t = {t[i]:.2f} s")
        ax.legend(loc="upper left", fontsize=8, ncol=min(k, 3))
        axes = [ax]
        ax.set_title(head)
    else:
        h = 9.0 * (z1 - z0) / (x1 - x0)  # panel height [in]: 9 in wide equal-aspect axes
        fig, grid = plt.subplots(k, 1, sharex=True, squeeze=False,
                                 figsize=(10, min(k * (h + 0.2) + 0.8, 40)))
        axes = list(grid[:, 0])
        for ax, i, p in zip(axes, idx, poses, strict=True):
            _draw_stairs(ax, s)
            _draw_pose(ax, p, "k")
            ax.text(0.01, 0.92, f"t = {t[i]:.2f} s", transform=ax.transAxes, va="top",
                    fontsize=9)
            ax.set_ylabel("z [m]")
        fig.suptitle(head)
    for ax in axes:
        ax.set_xlim(x0, x1)
        ax.set_ylim(z0, z1)
        ax.set_aspect("equal")
    axes[-1].set_xlabel("x [m]")
    if layout == "overlay":
        axes[0].set_ylabel("z [m]")
    fig.tight_layout()
    _save(fig, path)
    return [float(t[i]) for i in idx]


# --------------------------------------------------------------------------------------------
# animation


def _frame_indices(t: np.ndarray, fps: float, speed: float) -> np.ndarray:
    """Tick indices nearest to the frame times t0 + k * speed / fps [s]."""
    step = speed / fps
    times = np.arange(t[0], t[-1] + 1e-9, step)
    idx = np.searchsorted(t, times).clip(0, len(t) - 1)
    return np.unique(idx)


def animate(columns: Sequence[str], rows: Sequence[Sequence[Any]], g: Any, s: Any,
            path: str | Path, fps: int = 20, speed: float = 1.0, dpi: int = 80) -> int:
    """The run as an animation (GIF with Pillow, MP4 with ffmpeg): the robot on the stairs,
    wheel spokes turning with the integrated omega, a time label and per planar wheel its
    controller (PID, or the ramp state 2 decreasing / 3 increasing) and slip speed [mm/s].
    ``fps`` frames per second of the file; ``speed`` simulated seconds per real second.
    Rows are sub-sampled to the frame rate. Returns the number of frames."""
    from matplotlib import animation

    path = Path(path)
    sfx = _check_suffix(path, ANIM_SUFFIXES)
    if fps <= 0 or not math.isfinite(speed) or speed <= 0:
        raise FigureError(f"fps and speed must be > 0, got fps={fps}, speed={speed}")
    if sfx == ".mp4" and not animation.FFMpegWriter.isAvailable():
        raise FigureError(f"{path.name}: MP4 needs ffmpeg, which is not installed; "
                          "write a .gif instead")
    c = _table(columns, rows, ROBOT_COLUMNS)
    tick = _ticks(c)
    t = tick["t"]
    per: dict[int, dict[str, np.ndarray]] = {}
    for w in PLANAR:
        sel = c["wheel"] == w
        if sel.any():
            per[w] = {k: v[sel] for k, v in c.items()}
    # wheel angle [rad] from omega (trapezoid), for the spokes; absent -> fixed spokes
    theta: dict[int, np.ndarray] = {}
    for w, d in per.items():
        om = np.nan_to_num(d.get("omega", np.zeros_like(d["t"])))
        tt = d["t"]
        th = np.concatenate([[0.0], np.cumsum(0.5 * (om[1:] + om[:-1]) * np.diff(tt))])
        theta[w] = th
    frames = _frame_indices(t, fps, speed)
    poses = [robot_pose(g, tick["body_x"][i], tick["body_z"][i], tick["body_pitch"][i],
                        tick["linkage"][i]) for i in frames]

    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4.2))
    _draw_stairs(ax, s)
    x0, x1, z0, z1 = _bounds(poses, s)
    ax.set_xlim(x0, x1)
    ax.set_ylim(z0, z1 + 0.12)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    arts = _draw_pose(ax, poses[0], "k")
    ncol = len(poses[0]["colliders"])
    polys = arts[:ncol]  # as _draw_pose draws them
    rocker_b = arts[ncol]
    pins = arts[ncol + 1]
    circles = arts[ncol + 2:]
    spokes = [ax.plot([], [], color="k", lw=0.8, zorder=3)[0] for _ in range(3)]
    tlabel = ax.text(0.01, 0.97, "", transform=ax.transAxes, va="top", family="monospace",
                     fontsize=9)
    wlabel = ax.text(0.99, 0.97, "", transform=ax.transAxes, va="top", ha="right",
                     family="monospace", fontsize=8)
    names = ("w1", "w2", "w3")

    def status(w: int, i: int) -> str:
        d = per.get(w)
        if d is None:
            return f"{_WHEEL_NAME[w]:<9} -"
        j = min(i, len(d["t"]) - 1)
        st = d["state"][j] if "state" in d else math.nan
        kind = "PID       " if not math.isfinite(st) or st == 0 else \
            f"ramp {int(st)} {'dec' if int(st) == 2 else 'inc'}"
        sv = d["slip_velocity"][j] if "slip_velocity" in d else math.nan
        return f"{_WHEEL_NAME[w]:<9} {kind} slip {1000 * sv:7.1f} mm/s"

    def update(k: int) -> list[Any]:
        p = poses[k]
        i = int(frames[k])
        for pg, (_b, _g, poly) in zip(polys, p["colliders"], strict=True):
            pg.set_xy(poly)
        q = np.array(p["rocker_b"])
        rocker_b.set_data(q[:, 0], q[:, 1])
        pq = np.array([p["A"], p["B"], p["C"], p["D"]])
        pins.set_data(pq[:, 0], pq[:, 1])
        for j, (circ, nm) in enumerate(zip(circles, names, strict=True)):
            cx, cz = p["wheels"][nm]
            circ.center = (cx, cz)
            th = theta.get(j + 1)
            # rolling forward is clockwise in the x-z view
            a = -(th[min(i, len(th) - 1)] if th is not None else 0.0) + tick["body_pitch"][i]
            spokes[j].set_data([cx - p["r"] * math.cos(a), cx + p["r"] * math.cos(a)],
                               [cz - p["r"] * math.sin(a), cz + p["r"] * math.sin(a)])
        tlabel.set_text(f"t = {t[i]:6.2f} s   x = {tick['body_x'][i]:.3f} m")
        wlabel.set_text("\n".join(status(w, i) for w in PLANAR))
        return [*polys, rocker_b, pins, *circles, *spokes, tlabel, wlabel]

    anim = animation.FuncAnimation(fig, update, frames=len(frames), blit=False)
    writer: Any = (animation.PillowWriter(fps=fps) if sfx == ".gif"
                   else animation.FFMpegWriter(fps=fps))
    from stickslip_fw.runtime.files import write_via

    try:
        write_via(path, lambda tmp: anim.save(str(tmp), writer=writer, dpi=dpi), force=True,
                  suffix=sfx)
    finally:
        plt.close(fig)
    return len(frames)


# --------------------------------------------------------------------------------------------
# time series of a climb


def plot_climb(columns: Sequence[str], rows: Sequence[Sequence[Any]], path: str | Path,
               title: str = "Stairs climb") -> list[str]:
    """Time series of a stairs run per planar wheel (1 front solid, 2 middle dashed, 3 rear
    dotted): torque [Nm], omega [rad/s], alpha_hat [rad/s^2], slip speed [m/s], ramp state
    (only if a wheel runs traction control), traction [N] in the band mu_k N..mu_s N (one panel
    per wheel), normal force [N], body z [m] and pitch [deg]. Format by suffix (png, svg,
    pdf). Returns the panel names drawn."""
    from matplotlib.gridspec import GridSpec

    path = Path(path)
    _check_suffix(path, STATIC_SUFFIXES)
    c = _table(columns, rows, ("t", "wheel"))
    per = {w: {k: v[c["wheel"] == w] for k, v in c.items()} for w in PLANAR
           if (c["wheel"] == w).any()}
    if not per:
        raise FigureError("no rows of the planar wheels 1, 2, 3 in the trace")
    has = set(columns)
    panels: list[tuple[str, str]] = []
    for col, lab in (("torque", "torque [Nm]"), ("omega", "omega [rad/s]"),
                     ("alpha_hat", r"$\hat\alpha$ [rad/s$^2$]"),
                     ("slip_velocity", "slip speed [m/s]")):
        if col in has:
            panels.append((col, lab))
    if "state" in has and any(np.nan_to_num(d["state"]).max() > 0 for d in per.values()):
        panels.append(("state", "ramp state\n(0.25 s mean)"))
    if {"traction", "mu_s_n", "mu_k_n"} <= has:
        panels += [(f"traction{w}", f"traction {_WHEEL_NAME[w]} [N]") for w in per]
    elif "traction" in has:
        panels.append(("traction", "traction [N]"))
    if "normal_force" in has:
        panels.append(("normal_force", "normal force [N]"))
    if "body_z" in has:
        panels.append(("body_z", "body z [m]"))
    if "body_pitch" in has:
        panels.append(("body_pitch", "body pitch [deg]"))
    if not panels:
        raise FigureError("trace has none of the climb's quantities")
    plt = _plt()
    ncol = 2 if len(panels) > 3 else 1
    nrow = math.ceil(len(panels) / ncol)
    fig = plt.figure(figsize=(7 * ncol, 1.9 * nrow + 0.8))
    gs = GridSpec(nrow, ncol, figure=fig)
    axes: list[Any] = []
    for k in range(len(panels)):
        r_, c_ = divmod(k, ncol)
        last_odd = k == len(panels) - 1 and len(panels) % ncol
        spec = gs[r_, :] if last_odd else gs[r_, c_]
        axes.append(fig.add_subplot(spec, sharex=axes[0] if axes else None))
    tick = _ticks(c)
    for ax, (name, lab) in zip(axes, panels, strict=True):
        if name.startswith("traction") and name != "traction":
            w = int(name[-1])
            d = per[w]
            col, ls = _WHEEL_STYLE[w]
            ax.fill_between(d["t"], d["mu_k_n"], d["mu_s_n"], color=col, alpha=0.2, lw=0,
                            label=r"$\mu_k N$ .. $\mu_s N$")
            ax.plot(d["t"], d["traction"], color=col, ls=ls, lw=0.9, label="traction")
            ax.legend(loc="upper right", fontsize=7)
        elif name == "body_z":
            ax.plot(tick["t"], tick["body_z"], "k", lw=1)
        elif name == "body_pitch":
            ax.plot(tick["t"], np.degrees(tick["body_pitch"]), "k", lw=1)
        else:
            for w, d in per.items():
                col, ls = _WHEEL_STYLE[w]
                y = d[name]
                if name == "state":
                    if not np.nan_to_num(y).max() > 0:
                        continue
                    # the ramp chatters: raw steps faint, a 0.25 s running mean on top
                    ax.step(d["t"], y, color=col, lw=0.4, alpha=0.25, where="post")
                    ax.plot(d["t"], _running_mean(y, d["t"], 0.25), color=col, ls=ls, lw=1.2,
                            label=_WHEEL_NAME[w])
                    ax.set_yticks([2, 3])
                    ax.set_yticklabels(["2 dec", "3 inc"])
                else:
                    ax.plot(d["t"], y, color=col, ls=ls, lw=0.9, label=_WHEEL_NAME[w])
            if name == panels[0][0]:
                ax.legend(loc="upper right", fontsize=7)
        ax.set_ylabel(lab, fontsize=8)
        ax.grid(alpha=0.3)
    nb = len(panels)
    for k, ax in enumerate(axes):
        bottom = k >= nb - ncol or (nb % ncol and k == nb - 1)
        if bottom:
            ax.set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)
    return [p[0] for p in panels]


def _running_mean(y: np.ndarray, t: np.ndarray, window: float) -> np.ndarray:
    """Centred running mean of ``y`` over ``window`` [s] (NaN ignored)."""
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    k = max(1, round(window / dt))
    v = np.nan_to_num(y)
    m = np.isfinite(y).astype(float)
    ker = np.ones(k)
    num = np.convolve(v, ker, mode="same")
    den = np.convolve(m, ker, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / den, np.nan)


# --------------------------------------------------------------------------------------------
# Fig. 11


def _runs(flags: Sequence[bool]) -> list[tuple[int, int]]:
    """[start, end] index pairs of contiguous True runs."""
    out: list[tuple[int, int]] = []
    start = None
    for i, f in enumerate(flags):
        if f and start is None:
            start = i
        elif not f and start is not None:
            out.append((start, i - 1))
            start = None
    if start is not None:
        out.append((start, len(flags) - 1))
    return out


def plot_fig11(inc: Any, path: str | Path, alpha_max: float = 1.0) -> int:
    """Fig. 11: each wheel's angular acceleration [rad/s^2] from kinematic incompatibility over
    the rear-axle x [m] (an :class:`~stickslip_sim.stairs.design.Incompatibility`), singular
    configurations shaded, lines at +-``alpha_max`` (the paper's 1 rad/s^2) and at the
    measured max outside singular windows. Format by suffix. Returns the shaded windows."""
    path = Path(path)
    _check_suffix(path, STATIC_SUFFIXES)
    if not inc.t:
        raise FigureError("kinematic incompatibility run has no ticks")
    x = np.asarray(inc.x, dtype=float)
    al = np.asarray(inc.alpha, dtype=float).reshape(len(inc.t), 3)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 4.5))
    wins = _runs(list(inc.singular))
    for k, (i0, i1) in enumerate(wins):
        ax.axvspan(x[i0], max(x[i1], x[i0] + 1e-4), color="0.85", lw=0, zorder=0,
                   label="singular configuration" if k == 0 else None)
    for j, w in enumerate(PLANAR):
        col, ls = _WHEEL_STYLE[w]
        ax.plot(x, al[:, j], color=col, ls=ls, lw=1, label=_WHEEL_NAME[w])
    for sgn in (1, -1):
        ax.axhline(sgn * alpha_max, color="r", ls="--", lw=1,
                   label=rf"$\pm\alpha_{{max}}$ = {alpha_max:g} rad/s$^2$" if sgn > 0 else None)
        ax.axhline(sgn * inc.max_alpha, color="m", ls="-.", lw=1,
                   label=f"measured max {inc.max_alpha:.2f} rad/s$^2$" if sgn > 0 else None)
    lim = 2.5 * max(alpha_max, float(inc.max_alpha))
    clipped = float(np.nanmax(np.abs(al))) > lim
    if clipped:  # spikes in singular windows would flatten the rest
        ax.set_ylim(-lim, lim)
    ax.set_xlabel("rear axle x [m]")
    ax.set_ylabel(r"$\alpha$ [rad/s$^2$]" + (" (clipped)" if clipped else ""))
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8, ncol=2)
    top = "reached the top" if getattr(inc, "reached_top", False) else "did not reach the top"
    ax.set_title("Fig. 11: wheel angular acceleration from kinematic incompatibility "
                 f"({top}, {inc.t[-1]:.1f} s)")
    fig.tight_layout()
    _save(fig, path)
    return len(wins)


# --------------------------------------------------------------------------------------------
# the geometry drawing (docs/robot.md)


def draw_geometry(g: Any, s: Any, path: str | Path) -> None:
    """The linkage in its start pose, dimensioned, with the stairs ahead (png, svg, pdf)."""
    path = Path(path)
    _check_suffix(path, (".png", ".svg", ".pdf"))
    plt = _plt()
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(10, 8.5),
                                  gridspec_kw={"height_ratios": [1.3, 1]})
    p = robot_pose(g, 0.0, 0.0, 0.0, 0.0)
    _draw_pose(ax, p, "C0", lw=2.0)
    for name in ("A", "B", "C", "D"):
        x, z = p[name]
        ax.annotate(name, (x, z), xytext=(6, 4), textcoords="offset points", fontsize=11)
    for name, (x, z) in p["wheels"].items():
        ax.plot([x], [z], "+", color="k")
        ax.annotate(f"{name} ({x:.3f}, {z:.3f})", (x, z), xytext=(-34, 10),
                    textcoords="offset points", fontsize=9)
    ic = g.instant_centre()
    if ic is not None:
        ax.plot([ic[0]], [ic[1]], "x", color="C3", ms=9)
        ax.annotate("instant centre", ic, xytext=(8, -12), textcoords="offset points",
                    color="C3", fontsize=9)
        for a in (p["A"], p["B"]):  # the rockers' lines through the centre
            ax.plot([a[0], ic[0]], [a[1], ic[1]], ":", color="C3", lw=0.8)
    cm = g.chassis_com
    ax.plot([cm[0]], [cm[1]], "o", mfc="none", mec="C2", ms=10)
    ax.annotate("chassis CoM", cm, xytext=(8, 6), textcoords="offset points", color="C2",
                fontsize=9)
    ax.axhline(-g.r, color="0.4", lw=1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (chassis frame, rear axle at 0)")
    ax.set_ylabel("z [m]")
    la = math.dist(g.A, p["C"])
    ax.set_title(f"Linkage, flat start pose: rocker a |AC| = {la * 1e3:.0f} mm, rocker b "
                 f"|BD| = {g.rocker_b * 1e3:.0f} mm, coupler |CD| = {g.coupler * 1e3:.0f} mm, "
                 f"stops {math.degrees(g.stops[0]):.0f}/+{math.degrees(g.stops[1]):.0f} deg",
                 fontsize=10)
    ax.grid(alpha=0.3)
    _draw_stairs(ax2, s)
    p2 = robot_pose(g, 0.0, g.r, 0.0, 0.0)
    _draw_pose(ax2, p2, "C0")
    ax2.set_aspect("equal")
    ax2.set_xlabel("x [m]")
    ax2.set_ylabel("z [m]")
    ax2.set_title(f"Start on the stairs: {s.steps} steps of {s.rise * 1e3:.0f} mm rise, "
                  f"{s.run * 1e3:.0f} mm run; first riser at x = {s.first_riser:.2f} m; "
                  f"finish: rear axle at x = {s.last_riser + g.r:.2f} m", fontsize=10)
    ax2.axvline(s.last_riser + g.r, color="C3", ls="--", lw=1)
    ax2.set_xlim(-0.15, s.last_riser + 0.5)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)


def plot_search(scores: Sequence[float], climbs: Sequence[Sequence[str]],
                path: str | Path, title: str = "") -> None:
    """A linkage search's history: each design's score by evaluation order, the best so far,
    and how many of its climbs reached the top (png, svg, pdf)."""
    path = Path(path)
    _check_suffix(path, STATIC_SUFFIXES)
    if not scores:
        raise FigureError("the search evaluated no design")
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4.2))
    idx = np.arange(len(scores))
    s = np.array(scores, dtype=float)
    tops = np.array([sum(o == "top" for o in c) for c in climbs])
    # one colour per count of climbs at the top, every count drawn (a design scores 9 climbs)
    colours = ("0.6", "C1", "C2", "C0", "C4", "C5", "C6", "C8", "C9", "C3")
    for k in range(int(tops.max(initial=0)) + 1):
        sel = tops == k
        if sel.any():
            ax.plot(idx[sel], s[sel], "o", ms=4, color=colours[k % len(colours)],
                    label=f"{k} climbs at the top")
    ax.plot(idx, np.maximum.accumulate(s), "-", color="k", lw=1.2, label="best so far")
    ax.set_xlabel("design (evaluation order)")
    ax.set_ylabel("score")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_title(title or "linkage search")
    _save(fig, path)
