"""One object of a drive by SDO, typed by the EDS: ``stickslip drives get|set``.

The object's data type, access and range come from the EDS the emulator and the boot use
(:func:`stickslip_dbc.eds_path`); a real EPOS4 has more objects than ours (Maxon's EDS/XDD).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from stickslip_fw.bringup.drives import DriveError, DriveLink

__all__ = ["ObjectValue", "get_object", "guarded_reason", "parse_index", "parse_value",
           "set_object"]

#: objects ``drives set`` refuses without ``--force``: index -> why (one phrase)
_COMMANDING: dict[int, str] = {
    0x6040: "the controlword enables and commands the drive",
    0x6071: "the target torque commands the drive",
    0x1005: "the COB-ID SYNC decides which SYNC the drive obeys",
    0x1016: "the heartbeat consumer is the drive's guard against a lost controller",
    0x6007: "the abort connection option is what the drive does when its guard fires",
}
_PDO_OBJECTS = range(0x1400, 0x1C00)  # RPDO/TPDO communication and mapping parameters
_ENABLED = ("SWITCHED ON", "OPERATION ENABLED", "QUICK STOP ACTIVE")

#: value range per CiA 301 integer data type code: (low, high)
_INT_RANGE = {0x1: (0, 1), 0x2: (-(2**7), 2**7 - 1), 0x3: (-(2**15), 2**15 - 1),
              0x4: (-(2**31), 2**31 - 1), 0x5: (0, 2**8 - 1), 0x6: (0, 2**16 - 1),
              0x7: (0, 2**32 - 1), 0x15: (-(2**63), 2**63 - 1), 0x1B: (0, 2**64 - 1)}
_REAL = (0x8, 0x11)


class ObjectError(ValueError):
    """A bad INDEX[:SUB] or VALUE (one line)."""


@dataclass(frozen=True, slots=True)
class ObjectValue:
    """One object's value as read (or written and read back)."""

    node: int
    index: int
    sub: int
    name: str
    value: int | float | str
    raw: bytes

    def to_json(self) -> dict[str, Any]:
        return {"node": self.node, "index": self.index, "sub": self.sub, "name": self.name,
                "value": self.value, "raw": self.raw.hex()}

    def text(self) -> str:
        """``node 2: 0x6041:00 Statusword = 0x0250 (592)``."""
        v = self.value
        shown = (f"0x{v:0{2 * len(self.raw)}X} ({v})" if isinstance(v, int) and v >= 0
                 else str(v))
        return f"node {self.node}: 0x{self.index:04X}:{self.sub:02X} {self.name} = {shown}"


def parse_index(text: str) -> tuple[int, int]:
    """``0x6041`` or ``0x1016:1`` (hex with 0x or decimal) -> (index, sub)."""
    a, _, b = text.partition(":")
    try:
        index, sub = int(a, 0), int(b, 0) if b else 0
    except ValueError:
        raise ObjectError(f"{text!r}: give INDEX[:SUB] like 0x6041 or 0x1016:1") from None
    if not (0 <= index <= 0xFFFF and 0 <= sub <= 0xFF):
        raise ObjectError(f"{text!r}: index 0..0xFFFF, sub-index 0..0xFF")
    return index, sub


def _variable(node: int, index: int, sub: int) -> Any:
    import canopen
    from stickslip_dbc import eds_path

    od = canopen.import_od(str(eds_path()), node)
    if index not in od:
        raise ObjectError(f"0x{index:04X}: not in the EDS ({eds_path().name})")
    obj = od[index]
    if isinstance(obj, canopen.objectdictionary.ODVariable):
        if sub:
            raise ObjectError(f"0x{index:04X}:{sub:02X}: 0x{index:04X} has no sub-indices")
        return obj
    if sub not in obj:
        raise ObjectError(f"0x{index:04X}:{sub:02X}: no such sub-index in the EDS")
    return obj[sub]


def _name(var: Any) -> str:
    return str(var.name).split(".")[-1]


def parse_value(var: Any, text: str) -> int | float | str:
    """VALUE for ``var``: an integer (0x.. or decimal) within its data type's range (and the
    EDS's LowLimit/HighLimit), a number for REAL types; ObjectError otherwise."""
    dt = var.data_type
    if dt in _REAL:
        try:
            return float(text)
        except ValueError:
            raise ObjectError(f"{text!r}: not a number") from None
    if dt not in _INT_RANGE:
        return text
    try:
        v = int(text, 0)
    except ValueError:
        raise ObjectError(f"{text!r}: not an integer (0x.. or decimal)") from None
    lo, hi = _INT_RANGE[dt]
    if var.min is not None:
        lo = max(lo, var.min)
    if var.max is not None:
        hi = min(hi, var.max)
    if not lo <= v <= hi:
        raise ObjectError(f"0x{var.index:04X}:{var.subindex:02X} {_name(var)}: {v} out of "
                          f"range {lo}..{hi}")
    return v


def get_object(link: DriveLink, node: int, index: int, sub: int) -> ObjectValue:
    """SDO upload of ``index:sub``, decoded by the EDS's data type."""
    var = _variable(node, index, sub)
    if not var.readable:
        raise ObjectError(f"0x{index:04X}:{sub:02X} {_name(var)}: write-only")
    raw = link.upload(node, index, sub, _name(var))
    assert raw is not None
    if var.data_type in _INT_RANGE or var.data_type in _REAL:
        size = len(var) // 8
        if len(raw) < size:
            raise DriveError(node, f"0x{index:04X}:{sub:02X} {_name(var)}: {len(raw)} bytes, "
                                   f"expected {size}")
        raw = raw[:size]
    return ObjectValue(node, index, sub, _name(var), var.decode_raw(raw), raw)


def guarded_reason(link: DriveLink, node: int, index: int) -> str | None:
    """Why ``drives set`` refuses ``index`` without ``--force`` (None: it does not): an object
    that enables or commands the drive, decides which frames it obeys, or weakens its guard;
    0x6060 (modes of operation) while the drive is enabled (its statusword is read)."""
    if index in _COMMANDING:
        return _COMMANDING[index]
    if index in _PDO_OBJECTS:
        return "a PDO communication or mapping object decides which frames the drive obeys"
    if index == 0x6060:
        from stickslip_fw.bringup.drives import _state_name

        st = _state_name(link.statusword(node))
        if st in _ENABLED:
            return f"the modes of operation of an enabled drive ({st}) change what it does"
    return None


def set_object(link: DriveLink, node: int, index: int, sub: int, text: str, *,
               force: bool = False) -> ObjectValue:
    """SDO download of VALUE (range-checked against the EDS), read back and confirmed.

    Without ``force`` an object :func:`guarded_reason` names is refused (ObjectError, one
    line, nothing written): only ``drives jog`` enables a drive, with the drive's guard armed.
    """
    var = _variable(node, index, sub)
    if not var.writable:
        raise ObjectError(f"0x{index:04X}:{sub:02X} {_name(var)}: read-only")
    value = parse_value(var, text)
    if not force:
        why = guarded_reason(link, node, index)
        if why is not None:
            raise ObjectError(f"node {node}: 0x{index:04X}:{sub:02X} {_name(var)}: refused "
                              f"without --force ({why}; only `drives jog` enables a drive, "
                              "guarded); nothing was written")
    link.download(node, index, sub, var.encode_raw(value), _name(var))
    back = get_object(link, node, index, sub)
    if back.value != value:
        raise DriveError(node, f"0x{index:04X}:{sub:02X} {_name(var)}: wrote {value}, reads "
                               f"back {back.value}")
    return back
