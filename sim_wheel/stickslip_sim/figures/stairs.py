"""Figures of the stairs comparison: Fig. 13, Fig. 15 and the sweep's heatmaps (matplotlib).

Inputs are :class:`Trace` objects, per wheel time series, from a lockstep trace CSV (written
by ``stickslip sim stairs --out``: controller columns plus plant truth) or from a bus log
(``CTRL_TELEMETRY`` frames decoded through the DBC: torque and omega only, so Fig. 15 only).
Fig. 13's slip distance and dissipated work are the plant's own running integrals at its 1 ms
step where the source has them (robot traces' ``slip_distance`` / ``contact_work`` columns;
``PLANT_TRUTH`` frames of the emulator in a HIL bus log), so they end at Table 3's figures, and
the dissipated power is their mean over each sample interval [W]. Sources without them (the
single-wheel trace) fall back to integrating traction x slip velocity over the 10 ms samples,
which misses most of a slip spike shorter than a tick. Every figure is written atomically; the
format follows the file's suffix (png, svg, pdf).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FigureError", "Trace", "grey_key", "load_source", "plot_fig13", "plot_fig15",
           "plot_sweep_heatmaps", "trace_from_rows"]

FORMATS = (".png", ".svg", ".pdf")
WHEEL_NAMES = {1: "wheel 1 (front)", 2: "wheel 2 (middle)", 3: "wheel 3 (rear)",
               4: "wheel 4 (front)", 5: "wheel 5 (middle)", 6: "wheel 6 (rear)"}
_STYLES = ({"color": "tab:blue", "linestyle": "-"}, {"color": "tab:red", "linestyle": "--"},
           {"color": "tab:green", "linestyle": "-."}, {"color": "tab:purple", "linestyle": ":"})


class FigureError(ValueError):
    """Input unusable for the figure asked for; ``str()`` is one line."""


@dataclass
class Trace:
    """Per-wheel series: ``wheels[n][column]`` numpy arrays, ``t`` [s] among them.

    ``truth``: plant truth for Fig. 13 is present: slip_velocity [m/s] and either the
    running integrals (slip_distance [m], contact_work [J]) or traction [N].
    """

    wheels: dict[int, dict[str, np.ndarray]] = field(default_factory=dict)
    truth: bool = False
    source: str = ""


_COLUMNS = ("t", "torque", "omega", "slip_velocity", "traction", "slip_distance", "contact_work")


def trace_from_rows(columns: Sequence[str], rows: Sequence[Sequence[object]],
                    source: str = "") -> Trace:
    """A Trace from trace columns and rows (one row per wheel per tick)."""
    if "t" not in columns or "wheel" not in columns or "torque" not in columns:
        raise FigureError(f"{source or 'trace'}: needs columns t, wheel, torque")
    idx = {c: columns.index(c) for c in _COLUMNS if c in columns}
    wi = columns.index("wheel")
    acc: dict[int, dict[str, list[float]]] = {}
    for r in rows:
        w = int(float(r[wi]))  # type: ignore[arg-type]
        d = acc.setdefault(w, {c: [] for c in idx})
        for c, i in idx.items():
            v = r[i]
            d[c].append(float(v) if v not in ("", None) else math.nan)  # type: ignore[arg-type]
    truth = "slip_velocity" in idx and ("traction" in idx or "contact_work" in idx)
    return Trace({w: {c: np.asarray(v, float) for c, v in d.items()} for w, d in acc.items()},
                 truth, source)


def load_source(path: str | Path) -> Trace:
    """A lockstep trace CSV (by its header) or any bus log python-can reads."""
    import csv

    p = Path(path)
    if p.suffix.lower() == ".csv":
        with open(p, newline="") as f:
            rd = csv.reader(f)
            header = next(rd, [])
            if {"t", "wheel", "torque"} <= set(header):
                try:
                    return trace_from_rows(header, list(rd), p.name)
                except ValueError as exc:
                    raise FigureError(f"{p.name}: not a number in the trace: {exc}") from None
    from stickslip_fw.buslog.logio import LogFormatError, LogReadError

    from stickslip_sim.figures.log import PlotError, load_plot_data

    try:
        data = load_plot_data(p)
    except (LogFormatError, LogReadError, PlotError) as exc:
        raise FigureError(f"{p.name}: {str(exc).splitlines()[0]}") from None
    cols = ("t", "wheel", "torque", "omega")
    tr = trace_from_rows(cols, list(zip(*(data[c] for c in cols), strict=True)), p.name)
    if not tr.wheels:
        raise FigureError(f"{p.name}: no controller telemetry (CTRL_TELEMETRY) in the log")
    try:
        truth = _truth_from_log(p)
    except (LogFormatError, LogReadError) as exc:
        raise FigureError(f"{p.name}: {str(exc).splitlines()[0]}") from None
    for w, d in tr.wheels.items():
        if w in truth:
            d.update(_align(d["t"], *truth[w]))
    tr.truth = bool(truth) and all(w in truth for w in tr.wheels)
    return tr


def _truth_from_log(path: Path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """The emulator's PLANT_TRUTH frames of a bus log, per node: (t [s] from the log's first
    SYNC, like the telemetry rows; columns slip_velocity, slip_distance, contact_work)."""
    from stickslip_fw.buslog.logio import iter_log
    from stickslip_fw.wire.frames import CanAdapter, PlantTruth

    ad = CanAdapter()
    ids = {fc.frame_id for fc in ad.truth.values()}
    sync_id = ad.sync.frame_id
    t0: float | None = None
    acc: dict[int, tuple[list[float], list[tuple[float, float, float]]]] = {}
    for msg in iter_log(path):
        fid = msg.arbitration_id
        if fid == sync_id and t0 is None and not msg.is_error_frame:
            t0 = msg.timestamp
        if fid not in ids or t0 is None:
            continue
        try:
            f = ad.from_message(msg)
        except ValueError:  # FrameError: a malformed frame is left out of the figure
            continue
        if isinstance(f, PlantTruth):
            ts, vals = acc.setdefault(f.node, ([], []))
            ts.append(msg.timestamp - t0)
            vals.append((f.slip_velocity, f.slip_distance, f.contact_work))
    return {n: (np.asarray(ts, float), np.asarray(vals, float).reshape(-1, 3))
            for n, (ts, vals) in acc.items()}


#: the emulator sends a SYNC's truth right after its feedback, before the controller's
#: telemetry for that tick: a telemetry row at SYNC time t takes the last truth before t + 5 ms
_TRUTH_WINDOW = 0.005


def _align(t: np.ndarray, tt: np.ndarray, vals: np.ndarray) -> dict[str, np.ndarray]:
    """Truth columns sampled at the telemetry rows' times ``t`` [s] (NaN before the first)."""
    k = np.searchsorted(tt, t + _TRUTH_WINDOW, side="right") - 1
    out = {}
    for i, name in enumerate(("slip_velocity", "slip_distance", "contact_work")):
        col = np.full(len(t), math.nan)
        ok = k >= 0
        col[ok] = vals[k[ok], i]
        out[name] = col
    return out


def _planar(traces: Mapping[str, Trace]) -> list[int]:
    """Wheels to draw: 1..3 (one side) if any trace has them, else all present."""
    present = sorted({w for tr in traces.values() for w in tr.wheels})
    if not present:
        raise FigureError("no wheel data in the inputs")
    side = [w for w in present if w <= 3]
    return side or present


def _save(fig: Any, out: str | Path) -> None:
    p = Path(out)
    if p.suffix.lower() not in FORMATS:
        raise FigureError(f"{p.name}: unsupported figure format (use {', '.join(FORMATS)})")
    from stickslip_fw.runtime.files import write_via

    write_via(p, lambda tmp: fig.savefig(tmp, dpi=120, format=p.suffix.lower()[1:]),
              force=True)


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _cumulative(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Left-rectangle running integral of y over t (trace sample spacing)."""
    if len(t) < 2:
        return np.zeros_like(y)
    dt = np.diff(t, prepend=t[0])
    return np.cumsum(np.nan_to_num(y) * dt)


def _first_finite(a: np.ndarray) -> float:
    f = a[np.isfinite(a)]
    return float(f[0]) if len(f) else 0.0


def _dissipation(d: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(slip distance [m], dissipated power [W], dissipated work [J]) of one wheel's series,
    from the first sample on."""
    t = d["t"]
    if "slip_distance" in d and "contact_work" in d:  # the plant's own integrals
        s = d["slip_distance"] - _first_finite(d["slip_distance"])
        e = d["contact_work"] - _first_finite(d["contact_work"])
        p = np.zeros_like(e)
        if len(t) > 1:
            dt = np.diff(t)
            p[1:] = np.divide(np.diff(e), dt, out=np.zeros_like(dt), where=dt > 0)
        return s, p, e
    v, f = d["slip_velocity"], d["traction"]
    p = f * v
    return _cumulative(t, np.abs(v)), p, _cumulative(t, p)


def plot_fig13(traces: Mapping[str, Trace], out: str | Path, title: str | None = None) -> None:
    """Fig. 13: per wheel (columns) slip speed [m/s], slip distance [m], dissipated power
    [W] and dissipated work [J] over time, one line style per trace (controller)."""
    if not traces:
        raise FigureError("no inputs")
    for name, tr in traces.items():
        if not tr.truth:
            raise FigureError(f"{tr.source or name}: Fig. 13 needs plant truth (a lockstep "
                              f"trace, or a HIL bus log with the emulator's PLANT_TRUTH frames)")
    wheels = _planar(traces)
    plt = _plt()
    rows = (("slip speed [m/s]", "v"), ("slip distance [m]", "s"),
            ("dissipated power [W]", "p"), ("dissipated work [J]", "e"))
    fig, axes = plt.subplots(len(rows), len(wheels), sharex=True, squeeze=False,
                             figsize=(4.2 * len(wheels), 9))
    try:
        for j, w in enumerate(wheels):
            for k, (name, tr) in enumerate(traces.items()):
                d = tr.wheels.get(w)
                if d is None:
                    continue
                t = d["t"]
                slip, p, e = _dissipation(d)
                series = {"v": d["slip_velocity"], "s": slip, "p": p, "e": e}
                for i, (_, key) in enumerate(rows):
                    axes[i][j].plot(t, series[key], linewidth=0.9, label=name,
                                    **_STYLES[k % len(_STYLES)])
            axes[0][j].set_title(WHEEL_NAMES.get(w, f"wheel {w}"))
            axes[-1][j].set_xlabel("t [s]")
        for i, (label, _) in enumerate(rows):
            axes[i][0].set_ylabel(label)
            for ax in axes[i]:
                ax.grid(True, alpha=0.3)
        axes[0][0].legend(loc="upper left", fontsize="small")
        fig.suptitle(title or "Fig. 13: slip and dissipation at the wheel-stair contact")
        fig.tight_layout()
        _save(fig, out)
    finally:
        plt.close(fig)


def plot_fig15(traces: Mapping[str, Trace], out: str | Path, title: str | None = None) -> None:
    """Fig. 15: applied torque [Nm] per wheel over time, one line style per trace."""
    if not traces:
        raise FigureError("no inputs")
    wheels = _planar(traces)
    plt = _plt()
    fig, axes = plt.subplots(len(wheels), 1, sharex=True, squeeze=False,
                             figsize=(10, 2.6 * len(wheels) + 0.8))
    try:
        for i, w in enumerate(wheels):
            ax = axes[i][0]
            for k, (name, tr) in enumerate(traces.items()):
                d = tr.wheels.get(w)
                if d is not None:
                    ax.plot(d["t"], d["torque"], linewidth=0.9, label=name,
                            **_STYLES[k % len(_STYLES)])
            ax.set_ylabel(f"{WHEEL_NAMES.get(w, f'wheel {w}')}\ntorque [Nm]")
            ax.grid(True, alpha=0.3)
        axes[0][0].legend(loc="upper right", fontsize="small")
        axes[-1][0].set_xlabel("t [s]")
        fig.suptitle(title or "Fig. 15: applied wheel torque")
        fig.tight_layout()
        _save(fig, out)
    finally:
        plt.close(fig)


#: Heatmaps of the sweep: (x factor, y factor) pairs drawn when the rows vary both.
HEATMAP_PAIRS = (("mu_s", "mu_k"), ("rise", "J"))
HEATMAP_METRICS = (("reduction_slip_distance", "total slip"),
                   ("reduction_contact_work", "contact work"))


def plot_sweep_heatmaps(rows: Sequence[dict[str, Any]], out_dir: str | Path,
                        reference: Any = None) -> list[Path]:
    """For each pair of :data:`HEATMAP_PAIRS` that the rows vary (others at the reference):
    the reduction [%] of total slip and of contact work by traction control against the
    tuned baseline, colour on a diverging scale (blue: traction control less), each cell
    labelled with the value and the outcome when a run did not reach the top. Returns the
    files written (``heatmap_<metric>_<x>_<y>.png``)."""
    from stickslip_sim.stairs.sweep import AXES, REFERENCE

    ref = reference if reference is not None else REFERENCE
    plt = _plt()
    written: list[Path] = []
    for x, y in HEATMAP_PAIRS:
        others = [a for a in AXES if a not in (x, y)]
        sel = [r for r in rows if all(r[a] == getattr(ref, a) for a in others)]
        xs = sorted({r[x] for r in sel})
        ys = sorted({r[y] for r in sel})
        if len(xs) < 2 or len(ys) < 2:
            continue
        for key, what in HEATMAP_METRICS:
            grid = np.full((len(ys), len(xs)), np.nan)
            notes: dict[tuple[int, int], str] = {}
            for r in sel:
                i, j = ys.index(r[y]), xs.index(r[x])
                v = r[key]
                if v is not None and r["both_top"]:
                    grid[i, j] = v
                    notes[(i, j)] = f"{v:+.0f}%" + ("\nwins" if r["wins"] else "")
                else:
                    notes[(i, j)] = (f"vel {r['velocity_outcome']}\n"
                                     f"trac {r['traction_outcome']}")
            lim = max(10.0, float(np.nanmax(np.abs(grid)))) if np.isfinite(grid).any() else 10.0
            missing = [(i, j) for i in range(len(ys)) for j in range(len(xs))
                       if (i, j) not in notes]
            key_lines = grey_key(len(notes) > int(np.isfinite(grid).sum()), bool(missing), x, y)
            fig, ax = plt.subplots(figsize=(1.3 * len(xs) + 2.5,
                                            1.0 * len(ys) + 1.8 + 0.3 * len(key_lines)))
            try:
                im = ax.imshow(grid, origin="lower", cmap="RdBu", vmin=-lim, vmax=lim,
                               aspect="auto")
                ax.set_facecolor(_GREY)  # cells without a figure: see the key below
                for i, j in missing:  # points not in the grid: hatched, not plain grey
                    ax.add_patch(_patch(plt, (j - 0.5, i - 0.5), 1.0, 1.0))
                key_handles = _key_handles(plt, key_lines)
                if key_handles:
                    ax.legend(handles=key_handles, loc="upper center", fontsize=8,
                              bbox_to_anchor=(0.5, -0.12), frameon=False)
                for (i, j), s in notes.items():
                    dark = np.isfinite(grid[i, j]) and abs(grid[i, j]) > 0.6 * lim
                    ax.text(j, i, s, ha="center", va="center", fontsize=8,
                            color="white" if dark else "black")
                ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
                ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
                ax.set_xlabel(_axis_label(x))
                ax.set_ylabel(_axis_label(y))
                fig.colorbar(im, ax=ax, label=f"reduction of {what} [%]")
                ax.set_title(f"traction vs tuned velocity control: {what}", fontsize=10)
                fig.tight_layout()
                p = Path(out_dir) / f"heatmap_{key.removeprefix('reduction_')}_{x}_{y}.png"
                _save(fig, p)
                written.append(p)
            finally:
                plt.close(fig)
    return written


_GREY = "0.8"


def _patch(plt: Any, xy: tuple[float, float], w: float, h: float) -> Any:
    """A hatched cell (or key swatch): a point the sweep did not run."""
    return plt.Rectangle(xy, w, h, facecolor="white", edgecolor="0.6", hatch="//",
                         linewidth=0)


def grey_key(unfinished: bool, missing: bool, x: str, y: str) -> list[str]:
    """The key's lines for the cells without a colour: ``unfinished`` (grey, a climb did not
    reach the top; the cell names each controller's outcome) and ``missing`` (hatched, the
    point is not in the grid; for mu_s x mu_k the points with mu_k >= mu_s)."""
    lines = []
    if unfinished:
        lines.append("grey: a climb did not reach the top, no figure "
                     "(cell: velocity / traction outcome)")
    if missing:
        why = ": mu_k >= mu_s, no stick-slip band" if {x, y} == {"mu_s", "mu_k"} else ""
        lines.append(f"hatched: not run (not in the grid{why})")
    return lines


def _key_handles(plt: Any, labels: list[str]) -> list[Any]:
    handles = []
    for label in labels:
        if label.startswith("grey"):
            handles.append(plt.Rectangle((0, 0), 1, 1, facecolor=_GREY, label=label))
        else:
            h = _patch(plt, (0, 0), 1, 1)
            h.set_linewidth(0.8)
            h.set_label(label)
            handles.append(h)
    return handles


def _axis_label(a: str) -> str:
    from stickslip_sim.stairs.sweep import UNITS

    names = {"mu_s": "mu_s", "mu_k": "mu_k", "rise": "stair rise", "J": "wheel inertia J",
             "v_ref": "speed v_ref", "payload": "payload"}
    u = UNITS.get(a, "")
    return f"{names.get(a, a)} [{u}]" if u else names.get(a, a)


def draw_figures(files: Sequence[str | Path], names: Sequence[str], fig13: str | Path | None,
                 fig15: str | Path | None) -> list[str]:
    """Figs. 13 and/or 15 of the runs ``files`` (legend ``names``); the paths written."""
    traces = {n: load_source(f) for n, f in zip(names, files, strict=True)}
    if fig13 is not None:
        plot_fig13(traces, fig13)
    if fig15 is not None:
        plot_fig15(traces, fig15)
    return [str(p) for p in (fig13, fig15) if p is not None]
