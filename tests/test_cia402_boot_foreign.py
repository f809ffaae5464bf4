"""Issue 17 M3: a foreign SDO client on a drive's channel during the boot (the original input:
a second master reading the statusword 0x6041, answer 0x4B, while the boot waits for its own
answer) is ignored and counted; the boot completes. Lockstep loopback, deterministic."""

from __future__ import annotations

import can
from stickslip_fw.config import DrivesConfig
from stickslip_fw.profiles.cia402 import Cia402Profile, cia402_adapter
from stickslip_fw.profiles.cia402.guard import sdo_answers
from stickslip_fw.wire.ds402 import State, TorqueScale
from stickslip_sim.drives.canopen_loopback import SyncLoopbackBus
from stickslip_sim.drives.cia402 import Cia402DriveEmulatorNode
from stickslip_sim.drives.model import DriveModel, DriveParams
from stickslip_sim.harness.lockstep import WheelScenario

READ_6041 = bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0])


class SecondMaster:
    """The drives, and a second master whose SDO upload of 0x6041 reaches the drive just
    before every ``every``-th request of ours: its answer (0x4B) comes first."""

    def __init__(self, emu: Cia402DriveEmulatorNode, every: int) -> None:
        self.emu, self.every, self.n, self.sent = emu, every, 0, 0

    def handle(self, msg: can.Message, t: float) -> list[can.Message]:
        out: list[can.Message] = []
        if 0x600 < msg.arbitration_id <= 0x67F:
            self.n += 1
            if self.n % self.every == 0:
                self.sent += 1
                out += self.emu.handle(can.Message(arbitration_id=msg.arbitration_id,
                                                   data=READ_6041, is_extended_id=False), t)
        return out + self.emu.handle(msg, t)


def _boot(every: int) -> tuple[Cia402Profile, Cia402DriveEmulatorNode, SecondMaster, object]:
    scn = WheelScenario()
    emu = Cia402DriveEmulatorNode(scn.wheels((1, 2)), {n: DriveModel(DriveParams())
                                                       for n in (1, 2)},
                                  scale=TorqueScale(0.177, 80.0, 0.9))
    emu.power_on(0.0)
    rogue = SecondMaster(emu, every)
    prof = Cia402Profile(cia402_adapter().codec, DrivesConfig(profile="cia402"), 0.01)
    bus = SyncLoopbackBus(rogue, lambda: 0.0)
    try:
        rep = prof.boot(bus, (1, 2))
    finally:
        bus.shutdown()
    return prof, emu, rogue, rep


def test_foreign_sdo_answers_during_the_boot_are_ignored_and_counted() -> None:
    prof, emu, rogue, rep = _boot(every=3)  # (before: "Unexpected response 0x4B", exit 1)
    assert rogue.sent > 20
    info = rep.info  # type: ignore[attr-defined]
    assert info[1]["foreign_sdo"] + info[2]["foreign_sdo"] == rogue.sent
    assert all(emu.state(n) is State.OPERATION_ENABLED for n in (1, 2))
    drives = prof.report()["drives"]
    assert isinstance(drives, dict)
    assert drives["1"]["foreign"]["sdo"] == info[1]["foreign_sdo"]


def test_a_second_master_on_every_request_still_boots() -> None:
    _, emu, rogue, _ = _boot(every=1)
    assert rogue.sent > 60
    assert all(emu.state(n) is State.OPERATION_ENABLED for n in (1, 2))


def test_which_answers_are_ours() -> None:
    mux = bytes([0x41, 0x60, 0x00])
    dl = bytes([0x2B, 0x40, 0x60, 0, 6, 0, 0, 0])
    up = bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0])
    assert not sdo_answers(dl, bytes([0x40, 0x60, 0]),
                           bytes([0x4B, 0x41, 0x60, 0, 0x37, 2, 0, 0]))  # the 0x4B of M3
    assert sdo_answers(dl, bytes([0x40, 0x60, 0]), bytes([0x60, 0x40, 0x60, 0, 0, 0, 0, 0]))
    assert sdo_answers(up, mux, bytes([0x4B, 0x41, 0x60, 0, 0x37, 2, 0, 0]))
    assert not sdo_answers(up, mux, bytes([0x4B, 0x64, 0x60, 0, 0, 0, 0, 0]))  # another object
    assert not sdo_answers(up, mux, bytes([0x80, 0x64, 0x60, 0, 0, 0, 2, 6]))  # its abort
    assert sdo_answers(up, mux, bytes([0x80, 0x41, 0x60, 0, 0, 0, 2, 6]))
    assert sdo_answers(bytes([0x70, 0, 0, 0, 0, 0, 0, 0]), mux, bytes([0x10] + [0] * 7))
    assert not sdo_answers(bytes([0x70, 0, 0, 0, 0, 0, 0, 0]), mux, bytes([0x00] + [0] * 7))
    assert not sdo_answers(up, mux, bytes([0x4B, 0x41, 0x60]))  # short
