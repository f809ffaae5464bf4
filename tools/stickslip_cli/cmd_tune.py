"""``stickslip tune get|set``: controller parameters of the running daemon, over CAN.

A thin shell over :func:`stickslip_fw.buslog.tuneclient.tune_request` (TUNE_REQUEST /
TUNE_RESPONSE of the DBC; parameter ids, op codes and result codes from its value tables).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import click

from stickslip_cli.busopts import bus_options, open_cli_bus
from stickslip_cli.common import adapter_from, domain_errors
from stickslip_cli.inputs import TOML_FILE, wait_seconds

__all__ = ["COMMANDS", "tune"]


def _fmt(v: float) -> str:
    from stickslip_fw.buslog.tuneclient import float32_short

    return f"{float32_short(v):.9g}"


def _wheel_label(w: int) -> str:
    return "all wheels" if w == 0 else f"wheel {w}"


def _common(fn: Any) -> Any:
    fn = click.option("--timeout", type=wait_seconds(), default=1.0,
                      show_default=True, help="Seconds to wait for the acknowledgement.")(fn)
    fn = bus_options(fn)
    fn = click.option("-w", "--wheel", type=click.IntRange(0, 127), default=0, show_default=True,
                      help="Drive node 1..6, or 0 = every wheel the parameter applies to "
                           "(traction or velocity wheels).")(fn)
    return fn


def _check_local(adapter: Any, name: str, wheel: int) -> None:
    """Refuse an unknown name or wheel before anything is sent."""
    from stickslip_fw.buslog.tuneclient import tunable_names

    names = tunable_names(adapter)
    if name not in names:
        raise click.BadParameter(f"unknown parameter {name!r}; valid: {', '.join(names)}",
                                 param_hint="NAME")
    if wheel != 0 and wheel not in adapter.nodes:
        raise click.BadParameter(
            f"{wheel}: must be 0 (all) or one of {', '.join(map(str, adapter.nodes))}",
            param_hint="--wheel")


def _exchange(adapter: Any, bus_opts: dict[str, Any], op: str, name: str,
              value: float, wheel: int, timeout: float) -> Any:
    from stickslip_fw.buslog import tuneclient

    bus = open_cli_bus(bus_opts["interface"], bus_opts["channel"], bus_opts["bitrate"],
                       config_path=bus_opts["bus_config"])
    try:
        return tuneclient.tune_request(bus, adapter, op, name, value, wheel, timeout)
    except tuneclient.TuneError as exc:
        raise click.ClickException(str(exc)) from None
    finally:
        bus.shutdown()


def _refused(adapter: Any, name: str, resp: Any) -> click.ClickException:
    from stickslip_fw.buslog.tuneclient import result_name

    code = result_name(adapter, resp.result)
    if code == "DISABLED":
        return click.ClickException(
            "refused: tuning is disabled on the daemon (set [tuning] enabled = true in its "
            "config and restart it); nothing changed")
    if code == "INVALID_VALUE":
        return click.ClickException(
            f"refused: {code}; {name} still {_fmt(resp.value)} ({_wheel_label(resp.wheel)})")
    return click.ClickException(f"refused: {code} ({name}, {_wheel_label(resp.wheel)})")


@click.group("tune", context_settings={"help_option_names": ["-h", "--help"]},
             short_help="Read or change parameters of the running daemon over CAN.")
def tune() -> None:
    """Read or change controller parameters of the running daemon over CAN.

    Names (from the DBC): traction k_i k_d alpha_max alpha_min sigma tau_v tau_max tau_min,
    and the governed variant's release restick_alpha hold_time k_slow slow_band gov_v_ref
    (its [traction] v_ref) gov_kp gov_ki; velocity kp ki kd v_ref. Bounds are the
    parameters' own. A refused value changes nothing and exits non-zero.

    \b
    Examples:
      stickslip tune get alpha_max -i socketcan -c vcan0
      stickslip tune set k_i 5.0 -i socketcan -c vcan0 --save robot.toml
      stickslip tune set v_ref 0.08 --wheel 1 -i socketcan -c vcan0
      stickslip tune set release 0.5 -i socketcan -c vcan0 --save robot.toml
    """


@tune.command("get", short_help="Print a parameter's value in effect on the daemon.")
@click.argument("name")
@_common
@click.pass_context
@domain_errors
def get(ctx: click.Context, /, name: str, wheel: int, timeout: float, **bus_opts: Any) -> None:
    """Print the value of parameter NAME in effect on the daemon."""
    from stickslip_fw.buslog.tuneclient import result_name

    adapter = adapter_from(ctx)
    _check_local(adapter, name, wheel)
    resp = _exchange(adapter, bus_opts, "get", name, 0.0, wheel, timeout)
    if result_name(adapter, resp.result) != "OK":
        raise _refused(adapter, name, resp)
    click.echo(f"{name} = {_fmt(resp.value)} ({_wheel_label(wheel)})")


def _is_number(arg: str) -> bool:
    try:
        float(arg)
    except ValueError:
        return False
    return True


class _NegativeValues(click.Command):
    """A negative number (``-1.5``, ``-inf``) is a VALUE, not an option: click would read
    ``-inf`` as ``-i nf`` (the interface option) and then miss VALUE. Such an argument is
    passed on with a leading space (``float()`` ignores it)."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        args = [f" {a}" if a.startswith("-") and _is_number(a) else a for a in args]
        return super().parse_args(ctx, args)


@tune.command("set", cls=_NegativeValues, context_settings={"ignore_unknown_options": True},
              short_help="Set a parameter on the running daemon.")
@click.argument("name")
@click.argument("value", type=float)
@_common
@click.option("--save", "save", type=TOML_FILE,
              default=None,
              help="Also write the accepted value into this config file ([traction] or "
                   "[velocity]), atomically, keeping its comments. Needs --wheel 0.")
@click.pass_context
@domain_errors
def set_(ctx: click.Context, /, name: str, value: float, wheel: int, timeout: float,
         save: Path | None, **bus_opts: Any) -> None:
    """Set parameter NAME to VALUE on the daemon (validated there; refused = unchanged)."""
    from stickslip_fw.buslog import tuneclient

    adapter = adapter_from(ctx)
    _check_local(adapter, name, wheel)
    from stickslip_fw.core import limits

    bound = limits.bound_for(tuneclient.config_section(name), name)
    if bound is not None:  # the same bounds as the daemon and the config (core/limits.py)
        try:
            bound.check(name, value)
        except limits.BoundError as exc:
            raise click.BadParameter(exc.reason, param_hint="VALUE") from None
    if not math.isfinite(value):
        raise click.BadParameter(f"{value!r}: must be a finite number", param_hint="VALUE")
    section = tuneclient.config_section(name)
    if save is not None:
        from stickslip_fw.config import load_config

        if wheel != 0:
            raise click.BadParameter(
                f"the config's [{section}] applies to every {section} wheel; set it on all "
                "of them (--wheel 0) to --save it", param_hint="--save")
        load_config(save)  # a broken config is reported before the daemon is changed
    resp = _exchange(adapter, bus_opts, "set", name, value, wheel, timeout)
    if tuneclient.result_name(adapter, resp.result) != "OK":
        raise _refused(adapter, name, resp)
    click.echo(f"{name} = {_fmt(resp.value)} ({_wheel_label(wheel)}, accepted)")
    if save is not None:
        from stickslip_fw.config import save_tuning
        from stickslip_fw.node import tune_field

        v = tuneclient.float32_short(resp.value)
        key = tune_field(name)  # gov_v_ref is [traction] v_ref
        try:
            save_tuning(save, section, {key: v})
        except (ValueError, OSError) as exc:
            s = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise click.ClickException(f"accepted by the daemon but not saved: {s}") from None
        click.echo(f"saved {key} = {v:.9g} to {save} [{section}]")


COMMANDS: list[click.Command] = [tune]
