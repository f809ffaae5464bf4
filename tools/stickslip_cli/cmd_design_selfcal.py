"""``stickslip design selfcal``: the self-calibrating traction variant's parameters from the
robot file (:func:`stickslip_sim.stairs.param_design.derive_selfcal`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from stickslip_cli.cmd_stairs import _robot_options, _write_traction, build_scenario, design
from stickslip_cli.common import domain_errors, echo_json


def _free_values(items: tuple[str, ...]) -> dict[str, float]:
    out: dict[str, float] = {}
    for it in items:
        name, sep, value = it.partition("=")
        try:
            if not sep:
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise click.BadParameter(f"{it!r}: expected NAME=VALUE", param_hint="--free") from None
    return out


@design.command("selfcal", short_help="Selfcal traction parameters from the robot file.")
@_robot_options
@click.option("--free", "free", multiple=True, metavar="NAME=VALUE",
              help="A free parameter's value (repeatable): alpha_margin, release, slow_band, "
                   "gov_gain (defaults and bounds in docs/controller.md).")
@click.option("--json", "as_json", is_flag=True, help="Print the design as JSON.")
@click.option("--write", "write", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the derived [traction] values (variant = \"selfcal\") into this robot "
                   "config file, keeping its comments and other tables.")
@click.option("--force", is_flag=True, help="With --write: create the file if it does not exist.")
@domain_errors
def design_selfcal(free: tuple[str, ...], as_json: bool, write: Path | None, force: bool,
                   **kw: Any) -> None:
    """The selfcal traction variant's full parameters, derived from the robot geometry.

    alpha_max by eq. 7 (the kinematic-incompatibility climb) + alpha_margin, capped by eq. 8
    at the light end of a wheel's static load; k_i from the speed; restick_alpha and
    hold_time from the deceleration after the release; the governor from the wheel's share of
    the robot; the wheel's J, B and r from the file. No friction value is an input: each
    wheel measures its own. Only the FREE_PARAMS are left open (--free).
    """
    from stickslip_sim.stairs.param_design import derive_selfcal

    if write is not None and not write.exists() and not force:
        raise click.BadParameter(f"{write} does not exist (--force creates it)",
                                 param_hint="--write")
    fv = _free_values(free)
    scn = build_scenario(**kw)
    try:
        d = derive_selfcal(scn.geometry, fv, stairs=scn.stairs)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--free") from None
    if write is not None:
        _write_traction(write, d.table())
    if as_json:
        echo_json({**d.as_dict(), "written": str(write) if write is not None else None})
        return
    width = max(len(v.name) for v in d.values)
    for v in d.values:
        click.echo(f"  {v.name:<{width}} = {v.value:<8.4g} {v.unit:<9} {v.reason}")
    for n in d.notes:
        click.echo(f"note: {n}")
    if write is not None:
        click.echo(f"wrote [traction] ({len(d.table())} keys) to {write}")


COMMANDS: list[Any] = []  # (``design selfcal`` joins the ``design`` group of cmd_stairs)
