"""Tuning over CAN as a service of the node: the tunable names, the gate (enable switch and a
token-bucket rate limit) and get/set against the wheels' parameters (a refused set changes
nothing)."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING

from stickslip_fw.core.params import ParameterError, PIDParams, TractionParams, replace_validated
from stickslip_fw.node.rejects import Rejects
from stickslip_fw.node.setup import TuningPolicy
from stickslip_fw.wire.frames import CanAdapter, TuneRequest, TuneResponse

if TYPE_CHECKING:
    from stickslip_fw.node.channel import WheelChannel

__all__ = ["PID_TUNABLE", "TRACTION_TUNABLE", "TUNE_FIELDS", "TuningService", "tune_field"]

log = logging.getLogger("stickslip_fw.node")

#: Tunable names (the DBC's ``tune_param`` value table, ids 1..8, then 13..20 for the governed
#: variant's own parameters, which the literal algorithm ignores).
TRACTION_TUNABLE = ("k_i", "k_d", "alpha_max", "alpha_min", "sigma", "tau_v", "tau_max", "tau_min",
                    "release", "restick_alpha", "hold_time", "k_slow", "slow_band", "gov_v_ref",
                    "gov_kp", "gov_ki")
PID_TUNABLE = ("kp", "ki", "kd", "v_ref")
#: Tunable name -> parameter field where they differ: the governor's setpoint is
#: ``TractionParams.v_ref``, but "v_ref" on the bus is the PID's (ids are per name).
TUNE_FIELDS = {"gov_v_ref": "v_ref"}


def tune_field(name: str) -> str:
    """The parameter dataclass field (and config key) a tunable name sets."""
    return TUNE_FIELDS.get(name, name)


class TuningService:
    """Answers TUNE_REQUESTs for a node's wheels; counts requests and accepted changes."""

    def __init__(self, policy: TuningPolicy, adapter: CanAdapter, period: float,
                 wheels: Mapping[int, WheelChannel], rejects: Rejects) -> None:
        self.policy = policy
        self._wheels = wheels
        self._wheel_list: Sequence[WheelChannel] = list(wheels.values())
        self._reject = rejects
        self._log = rejects.log
        self._tokens = float(policy.burst)
        self._token_rate = policy.rate * period
        self._result = adapter.choices("TUNE_RESPONSE", "tune_result")
        self._param_names = {v: k for k, v in adapter.choices("TUNE_REQUEST", "tune_param").items()}
        self._reply_wheels = {0, *adapter.nodes}
        self.requests = 0
        self.changes = 0

    @property
    def enabled(self) -> bool:
        return self.policy.enabled

    def refill(self) -> None:
        """One tick's worth of the rate limit's tokens."""
        self._tokens = min(self._tokens + self._token_rate, float(self.policy.burst))

    def gate(self, req: TuneRequest, tick: int) -> TuneResponse | None:
        """Rate limit (token bucket, also for refusals), then disabled or :meth:`tune`."""
        if self._tokens < 1.0:
            self._reject("tune_rate_limited", tick, "tuning request above the rate limit "
                         f"({self.policy.rate:g}/s, burst {self.policy.burst}): not answered")
            return None
        self._tokens -= 1.0
        if not self.policy.enabled:
            self._reject("tune_disabled", tick, "tuning request refused: tuning is disabled "
                         "([tuning] enabled = false)")
            wheel = req.wheel if req.wheel in self._reply_wheels else 0
            return TuneResponse(self._result["DISABLED"], wheel, req.param & 0xFF,
                                req.seq & 0xFF, 0.0)
        return self.tune(req, tick)

    def tune(self, req: TuneRequest, tick: int = 0) -> TuneResponse:
        """Answer a get/set request. A refused set changes nothing (not gated: see
        :meth:`gate`)."""
        self.requests += 1
        res = self._result
        name = self._param_names.get(req.param)
        # the response echoes the request; a wheel outside the DBC range is answered as 0
        wheel = req.wheel if req.wheel in self._reply_wheels else 0

        def reply(code: str, value: float = 0.0) -> TuneResponse:
            return TuneResponse(res[code], wheel, req.param, req.seq, value)

        if name is None:
            return reply("UNKNOWN_PARAM")
        if req.op not in (0, 1):
            return reply("BAD_REQUEST")
        is_traction = name in TRACTION_TUNABLE
        key = tune_field(name)
        kind = "traction" if is_traction else "velocity"
        if req.wheel == 0:
            targets = [w for w in self._wheel_list if w.setup.kind == kind]
        elif req.wheel in self._wheels:
            targets = [self._wheels[req.wheel]]
        else:
            return reply("BAD_WHEEL")
        if not targets or any(w.setup.kind != kind for w in targets):
            return reply("NOT_APPLICABLE")

        def params_of(w: WheelChannel) -> TractionParams | PIDParams:
            return w.setup.traction if is_traction else w.setup.pid

        if req.op == 0:
            return reply("OK", float(getattr(params_of(targets[0]), key)))
        try:
            new = [replace_validated(params_of(w), **{key: req.value}) for w in targets]
        except ParameterError as exc:
            self._log.warn("tune", tick, f"tuning refused: {exc}")
            return reply("INVALID_VALUE", float(getattr(params_of(targets[0]), key)))
        old_value = float(getattr(params_of(targets[0]), key))
        for w, p in zip(targets, new, strict=True):
            if isinstance(p, TractionParams):
                w.setup = replace(w.setup, traction=p)
            else:
                w.setup = replace(w.setup, pid=p)
            w.ctl.set_params(p)
        self.changes += 1
        log.warning("tuning: %s %s -> %s on wheels %s", name, old_value,
                    float(getattr(new[0], key)), [w.setup.node for w in targets])
        return reply("OK", float(getattr(new[0], key)))
