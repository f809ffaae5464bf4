"""The one screening of received frames (stickslip_fw.wire.screen) and its receivers."""

from __future__ import annotations

import can
import pytest
from stickslip_fw.buslog.decode import DecodeStats, decode_frames
from stickslip_fw.buslog.monitor import MonitorModel
from stickslip_fw.config import NODES, config_from_dict
from stickslip_fw.wire import screen
from stickslip_fw.wire.frames import CanAdapter, FrameError
from stickslip_fw.wire.screen import screen_frame
from stickslip_sim.config import build_drives, build_plant, emulator_config_of
from stickslip_sim.drives.native import DriveEmulatorNode

A = CanAdapter()


def _msg(**kw: object) -> can.Message:
    data = kw.pop("data", b"\x01")
    m = can.Message(arbitration_id=int(kw.pop("arbitration_id", A.sync.frame_id)),  # type: ignore[call-overload]
                    data=b"\x01", check=False,
                    is_extended_id=bool(kw.pop("is_extended_id", False)))
    m.data = data  # type: ignore[assignment]
    for k, v in kw.items():
        setattr(m, k, v)
    return m


CASES = [
    (_msg(), None),
    (_msg(arbitration_id=0x7FF), None),  # unknown to the DBC, but a good frame
    (_msg(arbitration_id=0), None),
    (_msg(is_extended_id=True), screen.EXTENDED_ID),
    (_msg(is_remote_frame=True), screen.REMOTE_FRAME),
    (_msg(is_error_frame=True), screen.ERROR_FRAME),
    (_msg(data="\x01"), screen.BAD_DATA),
    (_msg(data=None), screen.BAD_DATA),
    (_msg(arbitration_id=1 << 29), screen.BAD_ID),
    (_msg(arbitration_id=-1), screen.BAD_ID),
]


@pytest.mark.parametrize(("msg", "why"), CASES)
def test_screen_reasons(msg: can.Message, why: str | None) -> None:
    assert screen_frame(msg) == why


def test_screen_odd_ids() -> None:
    m = _msg()
    for bad in (True, 1.0, "128", None):
        m.arbitration_id = bad  # type: ignore[assignment]
        assert screen_frame(m) == screen.BAD_ID


def test_receivers_agree_on_bad_frames() -> None:
    """An id outside the 29-bit range was 'unknown' to decode and 'malformed' to the adapter;
    a SYNC whose payload is not bytes reached the emulator's unpack. One screen now."""
    huge = _msg(arbitration_id=1 << 30)
    with pytest.raises(FrameError) as exc:
        A.from_message(huge)
    assert exc.value.kind == "malformed"
    st = DecodeStats()
    assert list(decode_frames([huge], A.codec, st)) == []
    assert (st.malformed, st.unknown) == (1, 0)
    mon = MonitorModel(A)
    mon.feed(huge, 0.0)
    assert (mon.malformed, mon.unknown) == (1, 0)

    e = emulator_config_of(config_from_dict({}))
    emu = DriveEmulatorNode(build_plant(e, NODES), build_drives(e, NODES), A)
    for bad in (_msg(data="\x01"), _msg(is_remote_frame=True), _msg(is_error_frame=True)):
        assert emu.handle(bad, 0.0) == []
    assert emu.dropped == 3 and emu.syncs == 0
    assert emu.handle(_msg(data=b"\x01"), 0.0)  # a good SYNC is answered
