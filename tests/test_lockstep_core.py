"""The core-only lockstep path (no frames) against the frames path: the same climbs to the
last bit (trace rows, figures, energy, outcome), on the stairs and on the single wheel."""

from __future__ import annotations

import math
import random
from dataclasses import replace
from typing import Any

import pytest
from stickslip_fw.config import default_config
from stickslip_fw.core.params import TractionParams, Variant
from stickslip_fw.node import WheelSetup
from stickslip_fw.wire.frames import CanAdapter
from stickslip_sim.harness.lockstep import LockstepRunner, WheelScenario, run_wheel
from stickslip_sim.stairs.scenario import StairsResult, StairsScenario, run_stairs

REF = StairsScenario()


def _figures(r: StairsResult) -> dict[str, Any]:
    s = r.summary()
    s.pop("frames")  # frames put on the bus: none on the core path
    return s


def _same(a: StairsResult, b: StairsResult) -> None:
    assert a.columns == b.columns
    assert len(a.rows) == len(b.rows) > 0
    for i, (ra, rb) in enumerate(zip(a.rows, b.rows, strict=True)):
        assert ra == rb, f"row {i} differs"
    assert repr(a.rows) == repr(b.rows)  # to the last bit (repr round-trips floats)
    assert repr(_figures(a)) == repr(_figures(b))
    assert a.lockstep.metrics == b.lockstep.metrics
    assert (a.outcome, a.time, a.lockstep.ticks, a.lockstep.stop_reason) == (
        b.outcome, b.time, b.lockstep.ticks, b.lockstep.stop_reason)


CLIMBS = {
    # the reference stairs, full climbs, each controller layout
    "traction": ("traction", REF, None),
    "velocity": ("velocity", REF, None),
    "traction-all": ("traction-all", REF, None),
    # the literal Table 2 algorithm (the wheel case's), the front PID as shipped
    "literal": ("traction", replace(REF, max_time=8.0), TractionParams(period=REF.period)),
    # other stairs and friction: a 90 mm riser at 1.0/0.8 (traction on every wheel climbs it)
    "riser90": ("traction-all", replace(REF, stairs=replace(REF.stairs, rise=0.09),
                                        friction=replace(REF.friction, mu_s=1.0, mu_k=0.8),
                                        max_time=10.0), None),
    # slippery, two drives per planar wheel (nodes 1..6)
    "mu0.5-sides2": ("traction", replace(REF, friction=replace(REF.friction, mu_s=0.5,
                                                                mu_k=0.35),
                                         sides=2, max_time=6.0), None),
    # a riser too tall: the climb ends stuck
    "stuck": ("velocity", replace(REF, stairs=replace(REF.stairs, rise=0.10), stuck_time=2.0,
                                  max_time=30.0), None),
    # SYNC sample jitter (the drives sample up to 4 ms late, seeded)
    "jitter": ("traction", replace(REF, jitter=0.004, seed=3, max_time=6.0), None),
    # both sides in 3-D, the right one slipperier
    "3d": ("traction", replace(REF, model="3d", max_time=4.0,
                               right_friction=replace(REF.friction, mu_s=0.6, mu_k=0.45)), None),
    # the self-calibrating variant (its friction estimates are trace columns)
    "selfcal": ("traction", replace(REF, max_time=5.0),
                replace(default_config().traction, variant=Variant.SELFCAL)),
}


@pytest.mark.parametrize("name", list(CLIMBS))
def test_core_path_equals_frames_path(name: str) -> None:
    controller, scn, tp = CLIMBS[name]
    a = run_stairs(controller, scn, tp)  # type: ignore[arg-type]
    b = run_stairs(controller, scn, tp, path="core")  # type: ignore[arg-type]
    _same(a, b)
    assert a.lockstep.frames > 0 and b.lockstep.frames == 0
    if name in ("traction", "velocity", "traction-all"):
        assert a.outcome == "top"
    if name == "stuck":
        assert a.outcome == "stuck"
    if name == "selfcal":
        assert {"friction_s", "friction_k"} <= set(a.columns)


@pytest.mark.parametrize("controller", ["traction", "velocity"])
def test_core_path_equals_frames_path_on_the_wheel(controller: str) -> None:
    scn = WheelScenario(duration=4.0)
    a = run_wheel(controller, scn)  # type: ignore[arg-type]
    b = run_wheel(controller, scn, path="core")  # type: ignore[arg-type]
    assert repr(a.rows) == repr(b.rows) and a.metrics == b.metrics and a.ticks == b.ticks == 400


def test_core_path_counts_like_the_frames_path() -> None:
    """The drive emulator's and the node's counters agree (no frame: none dropped)."""
    scn = WheelScenario(duration=1.0)
    out = []
    for frames in (True, False):
        r = LockstepRunner([WheelSetup(2, "traction")], scn.wheels((2,)), frames=frames)
        r.run(1.0)
        out.append((r.emu.syncs, r.emu.commands, r.emu.dropped, r.node.dropped,
                    dict(r.node.rejected), r.node.tick))
    assert out[0] == out[1]
    assert out[0][:2] == (100, 100)


def test_core_path_refuses_other_profiles_and_paths() -> None:
    scn = WheelScenario(duration=0.1)
    with pytest.raises(ValueError, match="native"):
        LockstepRunner([WheelSetup(2, "traction")], scn.wheels((2,)), profile="cia402",
                       frames=False)
    with pytest.raises(ValueError, match="path: must be one of frames, core"):
        run_stairs("traction", replace(REF, max_time=0.1), path="wire")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="path"):
        run_wheel("traction", scn, path="x")  # type: ignore[arg-type]


def test_quantiser_is_the_frames_round_trip() -> None:
    """The codec's quantiser gives what unpack(pack(v)) gives, bit for bit (the torque
    command's 1 mNm steps, its range check; every signal of the DBC builds one)."""
    a = CanAdapter()
    fc = a.command[2]
    q = fc.quantiser("torque")
    rng = random.Random(7)
    vals = [rng.uniform(-32.768, 32.767) for _ in range(20000)]
    vals += [-32.768, 32.767, 0.0, -0.0, 0.0005, -0.0005, 0.0015, 2.5e-4, 1e-12, 10.0]
    for v in vals:
        w = fc.unpack(fc.pack(v, 1, 0, 0))[0]
        got = q(v)
        assert (got, math.copysign(1.0, got), type(got)) == (w, math.copysign(1.0, w), type(w))
    with pytest.raises(ValueError, match="outside"):
        q(40.0)
    with pytest.raises(KeyError):
        fc.quantiser("nope")
    for name in a.codec.names():
        c = a.codec.message(name)
        for s in c.signal_names:
            c.quantiser(s)


def test_batch_climbs_run_the_core_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """A ClimbSpec runs the core path unless it asks for frames; the figures are the same."""
    from stickslip_sim.stairs import compare as cmp

    cfg = default_config()
    spec = cmp.ClimbSpec("traction", replace(REF, max_time=2.0), cfg.traction, cfg.velocity, "t")
    assert spec.path == "core"
    seen: list[str] = []
    real = cmp.run_stairs

    def spy(*a: Any, **kw: Any) -> StairsResult:
        seen.append(kw["path"])
        return real(*a, **kw)

    monkeypatch.setattr(cmp, "run_stairs", spy)
    core = cmp.run_climb(spec)
    frames = cmp.run_climb(replace(spec, path="frames"))
    assert seen == ["core", "frames"]
    assert repr(core) == repr(frames)
