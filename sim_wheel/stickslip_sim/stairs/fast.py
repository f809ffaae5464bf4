"""The compiled step loop: ``csrc/stairs_step.c`` built at first use against MuJoCo's headers.

The C loop does the arithmetic of :meth:`.multibody.MultibodyWheels._step_planar` (the
reference, and the fallback), and in its 3-D mode that of
:meth:`.robot3d.Robot3DPlant._step_python`: it runs ~3x faster, which the lockstep speed
target needs.
Built with the system C compiler (``cc``/``gcc``) into a cache folder
(``$STICKSLIP_CACHE``, else ``$XDG_CACHE_HOME/stickslip``, else ``~/.cache/stickslip``), keyed by
the source, MuJoCo's version and the compiler; loaded with ctypes. If there is no compiler or
the build fails, :func:`load` returns None with the reason in :data:`why_not` and the plant
runs the Python loop. ``STICKSLIP_PURE_PYTHON=1`` forces the Python loop.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import mujoco

__all__ = ["MAXF", "MAXW", "SLOTS", "Ctx", "Feat", "Law", "load", "why_not"]

SLOTS = 2
MAXW = 8
MAXF = 64
MAXP = 256  # (moving, fixed) geom pairs of the collision skip
SRC = Path(__file__).with_name("csrc") / "stairs_step.c"

why_not: str | None = None
_lib: ctypes.CDLL | None = None
_tried = False

_I = ctypes.c_int
_D = ctypes.c_double


class Feat(ctypes.Structure):
    """Mirror of the C ``Feat``: one side's stair features (the 3-D model's right side)."""

    _fields_ = [
        ("ntread", _I), ("nriser", _I), ("nnose", _I),
        ("tread", (_D * 3) * MAXF), ("riser", (_D * 3) * MAXF), ("nose", (_D * 2) * MAXF),
    ]


class Law(ctypes.Structure):
    """Mirror of the C ``Law``: a friction law (the 3-D model's right side)."""

    _fields_ = [("mu_s", _D), ("mu_k", _D), ("v_s", _D), ("v_k", _D)]


class Ctx(ctypes.Structure):
    """Mirror of the C ``Ctx`` (same order and types: ctypes lays it out as the C compiler;
    the planar fields' flat layout is that of the C ``Feat feat; Law law;``)."""

    _fields_ = [
        ("nw", _I), ("body", _I * MAXW), ("dof", _I * MAXW), ("motor", _I * MAXW),
        ("site", (_I * SLOTS) * MAXW), ("tact", (_I * SLOTS) * MAXW),
        ("nact", (_I * SLOTS) * MAXW), ("root", _I), ("r", _D),
        ("ntread", _I), ("nriser", _I), ("nnose", _I),
        ("tread", (_D * 3) * MAXF), ("riser", (_D * 3) * MAXF), ("nose", (_D * 2) * MAXF),
        ("mu_s", _D), ("mu_k", _D), ("v_s", _D), ("v_k", _D),
        ("k_c", _D), ("n_exp", _D), ("c_max", _D), ("d_max", _D),
        ("stop_act", _I), ("stop_qadr", _I), ("stop_dof", _I),
        ("stop_lo", _D), ("stop_hi", _D), ("stop_k", _D), ("stop_c", _D),
        ("stop_b", _D * 3), ("acc", _D * 5), ("w", (_D * 14) * MAXW),
        ("nused", _I), ("used", _I * (4 * MAXW * SLOTS)),
        ("max_iter", _I), ("tol", _D), ("redo", _D * 2),
        # 3-D (Robot3DPlant): wheels with side 1 meet feat2 with law2; a second stop; yaw
        ("three_d", _I), ("side", _I * MAXW), ("feat2", Feat), ("law2", Law),
        ("stop2_act", _I), ("stop2_qadr", _I), ("stop2_dof", _I), ("stop2_b", _D * 3),
        ("yaw", _D * 3),
        # the collision skip: (moving geom, fixed geom) pairs, pad [m], primed
        ("npair", _I), ("pair", (_I * 2) * MAXP), ("pad", _D), ("primed", _I),
        # the step's end velocities: 0 unchecked, 1 mj_fwdVelocity's parts, -1 all of it
        ("vel_mode", _I),
    ]


def _cache_dir() -> Path:
    env = os.environ.get("STICKSLIP_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "stickslip"


def _build() -> Path:
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if cc is None:
        raise RuntimeError("no C compiler (cc/gcc) on PATH")
    mj = Path(mujoco.__file__).parent
    libs = sorted(mj.glob("libmujoco.so*"))
    inc = mj / "include"
    if not libs or not (inc / "mujoco" / "mujoco.h").exists():
        raise RuntimeError(f"MuJoCo's headers or library not found in {mj}")
    lib = libs[0]
    src = SRC.read_bytes()
    key = hashlib.sha256(src + mujoco.__version__.encode() + cc.encode()).hexdigest()[:16]
    out_dir = _cache_dir()
    out = out_dir / f"stairs_step_{key}.so"
    if out.exists():
        return out
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
        tmp_so = Path(tmp) / out.name
        cmd = [cc, "-O2", "-fPIC", "-shared", "-ffp-contract=off", f"-I{inc}", str(SRC),
               "-o", str(tmp_so), str(lib), f"-Wl,-rpath,{mj}", "-lm"]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if r.returncode != 0:
            raise RuntimeError(f"compiling {SRC.name} failed: {r.stderr.strip()[:300]}")
        os.replace(tmp_so, out)  # atomic: concurrent builders race harmlessly
    return out


def load() -> ctypes.CDLL | None:
    """The compiled loop, or None (reason in :data:`why_not`)."""
    global _lib, _tried, why_not
    if os.environ.get("STICKSLIP_PURE_PYTHON"):
        why_not = "STICKSLIP_PURE_PYTHON is set"
        return None
    if _tried:
        return _lib
    _tried = True
    try:
        lib = ctypes.CDLL(str(_build()))
        if lib.ctx_size() != ctypes.sizeof(Ctx):
            raise RuntimeError(f"Ctx layout mismatch ({lib.ctx_size()} != {ctypes.sizeof(Ctx)})")
        lib.stairs_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.POINTER(Ctx),
                                    ctypes.POINTER(_D), _I]
        lib.stairs_step.restype = _I
        lib.stairs_settle.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.POINTER(Ctx), _D,
                                      _I]
        lib.stairs_settle.restype = _I
        _lib = lib
    except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
        why_not = str(exc)
        _lib = None
    return _lib
