"""The one finish rule (stickslip_sim.plants.climb): stuck from the physics, not a timer."""

from __future__ import annotations

from stickslip_sim.plants.climb import ClimbWatch, FinishRule


def test_a_wheel_gaining_height_is_progress_though_the_chassis_stands() -> None:
    rule = FinishRule(10.0, stuck_time=2.0, progress_step=0.005, max_time=100.0)
    w = ClimbWatch(rule, 0.0, 0.0, [0.06, 0.06, 0.06])
    t = 0.0
    z = 0.06
    while t < 20.0:  # the chassis stands; the front wheel creeps up a riser, 1 mm per 0.1 s
        t += 0.1
        z += 0.001
        assert w.update(t, 0.0, [z, 0.06, 0.06]) is None, t
    # the wheel stops climbing: stuck a window after its last gain of 5 mm
    last_gain = w.best_t
    while w.outcome is None:
        t += 0.1
        w.update(t, 0.0, [z, 0.06, 0.06])
    assert w.outcome == "stuck"
    assert w.time is not None and 2.0 < w.time - last_gain <= 2.1 + 1e-9


def test_a_wheel_bouncing_below_its_highest_is_not_progress() -> None:
    rule = FinishRule(10.0, stuck_time=2.0, max_time=100.0)
    w = ClimbWatch(rule, 0.0, 0.0, [0.06])
    out, k = None, 0
    while out is None:
        k += 1
        out = w.update(k * 0.01, 0.001, [0.06 + 0.004 * ((k % 2) * 2 - 1)])
    assert out == "stuck" and k == 201


def test_without_heights_the_chassis_alone_decides_and_max_time_is_a_timeout() -> None:
    w = ClimbWatch(FinishRule(1.0, stuck_time=1.0, max_time=50.0), 0.0)
    assert w.update(0.5, 0.0) is None
    assert w.update(1.2, 0.0) == "stuck"
    moving = ClimbWatch(FinishRule(100.0, stuck_time=1.0, max_time=5.0), 0.0)
    out, k = None, 0
    while out is None:  # moving all along: no stuck, the longest run ends it
        k += 1
        out = moving.update(k * 0.1, k * 0.01)
    assert out == "timeout" and k == 50
    assert ClimbWatch(FinishRule(1.0), 0.0, 0.0, [0.0]).update(0.1, 1.0, [0.0]) == "top"
