"""tests/hil_env.py's timing_claim (docs/testing.md, "Timing claims under load"): a claim
that holds passes; one that fails is skipped in one line naming the measured load if the host
was loaded, and fails if it was not."""

from __future__ import annotations

import time

import pytest
from hil_env import LOADED_PRESSURE, HostLoad, timing_claim


class _Load(HostLoad):
    def __init__(self, pressure: float) -> None:
        super().__init__()
        self._p = pressure
        self.stop()

    @property
    def pressure(self) -> float | None:
        return self._p


def test_a_claim_that_holds_passes_at_any_load() -> None:
    timing_claim(_Load(0.95), "fast", True)
    timing_claim(_Load(0.0), "fast", True)


def test_a_failed_claim_on_a_loaded_host_is_skipped_with_the_load() -> None:
    with pytest.raises(pytest.skip.Exception) as e:
        timing_claim(_Load(0.91), "the loop kept its period", False, "3 skipped")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("host too loaded for a timing claim (the loop")
    assert "some task waited for a CPU 91 %" in msg and "load average" in msg


def test_a_failed_claim_on_an_idle_host_fails() -> None:
    with pytest.raises(AssertionError, match=r"the loop kept its period: 3 skipped \(the host "
                       r"was not loaded: some task waited for a CPU 5 %"):
        timing_claim(_Load(0.05), "the loop kept its period", False, "3 skipped")
    assert LOADED_PRESSURE == 0.25


def test_host_load_measures_a_window() -> None:
    load = HostLoad()
    time.sleep(0.05)
    load.stop()
    p = load.pressure
    assert p is None or 0.0 <= p <= 1.5  # PSI can count a little over the wall time
    assert f"on {load.cores} cores" in load.describe()
