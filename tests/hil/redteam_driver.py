"""HIL driver: issue 24's attacks on a real daemon and emulator (processes on one bus).

Run *inside* the bus environment (a private network namespace for udp_multicast, or
anywhere for vcan0): ``python tests/hil/redteam_driver.py OUT INTERFACE CHANNEL``.

A ``stickslip emulate --profile cia402`` runs the drives; for each attack a fresh ``stickslip
run --profile cia402`` (the shipped ``[integrity]``: safe_stop) boots them, and this process,
a third node on the bus, attacks drive 2 once the daemon's SYNC is heard, with the issue's
original inputs:

* ``rpdo2_rogue``: RPDO2 enabled by SDO on COB-ID 0x240, mapped to 0x6071, sync type 1,
  answering every SYNC with 700 per mille for 3 s;
* ``rpdo1_flood``: drive 2's RPDO1 (0x202: 0x000F, 785 per mille) at 5 kHz for 3 s;
* ``sync_drift``: 0x1005 written to 0x81;
* ``forged_hb``: drive 2's heartbeat STOPPED (0x702 = 04) at 100 Hz for 1 s;
* ``stall``: the daemon stopped (SIGSTOP) for 0.5 s, then SIGCONT.

The drive's torque is read back from the drive (SDO upload of 0x6077, torque actual value)
while the attack goes on, with its statusword 0x6041 and NMT state (its own heartbeat).
Then a native emulator and two native ``stickslip run`` (``second_native``). Writes
OUT/result.json: per attack the daemon's exit code and summary and the reads.
"""

from __future__ import annotations

import json
import signal
import struct
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
from clicmd import EMULATOR_RT, stickslip_cmd
from stickslip_fw.runtime.bus import open_bus
from stickslip_sim.harness.launch import Child, kill_remaining

sys.path.insert(0, str(Path(__file__).parent))
from cia402_tools_driver import HANG_S, wait_for

NODES = range(1, 7)
DRIVE = 2
RUN_S = 8.0  # [s] each daemon's --duration (the attack ends well before)


def _frame(can_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


def drain(bus: can.BusABC) -> None:
    """Drop what queued up while nobody read (bounded)."""
    for _ in range(100_000):
        if bus.recv(0.0) is None:
            return


def sdo_write(bus: can.BusABC, index: int, sub: int, value: int, size: int) -> bool:
    """An expedited SDO download to drive 2; True if the drive confirmed it."""
    drain(bus)
    cmd = 0x23 | ((4 - size) << 2)
    bus.send(_frame(0x600 + DRIVE, struct.pack("<BHB", cmd, index, sub)
                    + (value & 0xFFFFFFFF).to_bytes(4, "little")))
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        m = bus.recv(0.05)
        if (m is not None and m.arbitration_id == 0x580 + DRIVE and len(m.data) == 8
                and struct.unpack_from("<HB", m.data, 1) == (index, sub)):
            return bool(m.data[0] == 0x60)
    return False


def sdo_read(bus: can.BusABC, index: int, signed: bool = False, sub: int = 0) -> int | None:
    """An SDO upload of drive 2's ``index``:``sub`` (None: no answer, e.g. NMT STOPPED)."""
    drain(bus)
    for _ in range(3):
        bus.send(_frame(0x600 + DRIVE, struct.pack("<BHB4x", 0x40, index, sub)))
        end = time.monotonic() + 0.2
        while time.monotonic() < end:
            m = bus.recv(0.05)
            if (m is not None and m.arbitration_id == 0x580 + DRIVE and len(m.data) == 8
                    and struct.unpack_from("<HB", m.data, 1) == (index, sub)
                    and m.data[0] & 0xE3 == 0x43):
                size = 4 - ((m.data[0] >> 2) & 3)
                return int.from_bytes(bytes(m.data[4:4 + size]), "little", signed=signed)
    return None


def nmt_state(bus: can.BusABC, timeout: float = 0.5) -> int | None:
    """Drive 2's NMT state from its own next heartbeat."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = bus.recv(0.05)
        if m is not None and m.arbitration_id == 0x700 + DRIVE and len(m.data) == 1:
            return int(m.data[0] & 0x7F)
    return None


def read_drive(bus: can.BusABC, at: float) -> dict[str, Any]:
    """Drive 2 as it says: torque actual value, statusword, NMT state, and whether its RPDO2
    is live (0x1401:1 COB-ID without bit 31, 0x1601:0 objects mapped: what the rogue set)."""
    return {"t": round(at, 3), "torque_pm": sdo_read(bus, 0x6077, signed=True),
            "statusword": sdo_read(bus, 0x6041), "nmt": nmt_state(bus),
            "rpdo2_cob": sdo_read(bus, 0x1401, sub=1), "rpdo2_mapped": sdo_read(bus, 0x1601)}


def attack_for(bus: can.BusABC, act: Callable[[float], None], seconds: float = 3.0,
               marks: tuple[float, ...] = (1.5, 2.9)) -> list[dict[str, Any]]:
    """Run ``act(t)`` over and over for ``seconds`` [s] (``t`` since the start); drive 2
    read (:func:`read_drive`) at each of ``marks`` [s]. Returns the reads."""
    reads = []
    left = list(marks)
    t0 = time.monotonic()
    while (t := time.monotonic() - t0) < seconds:
        if left and t >= left[0]:
            left.pop(0)
            reads.append(read_drive(bus, t))
        act(t)
    return reads


def rpdo2_rogue(bus: can.BusABC, daemon: Child) -> dict[str, Any]:
    writes = [(0x1401, 1, 0x80000302, 4), (0x1601, 0, 0, 1), (0x1601, 1, 0x60710010, 4),
              (0x1601, 0, 1, 1), (0x1401, 2, 1, 1), (0x1401, 1, 0x240, 4)]
    acks = [sdo_write(bus, *w) for w in writes]
    rogue = _frame(0x240, struct.pack("<h", 700))
    answered = 0

    def answer_sync(_t: float) -> None:
        nonlocal answered
        m = bus.recv(0.02)
        if m is not None and m.arbitration_id == 0x080:
            bus.send(rogue)
            answered += 1

    reads = attack_for(bus, answer_sync)
    return {"sdo_acks": acks, "syncs_answered": answered, "reads": reads}


def rpdo1_flood(bus: can.BusABC, daemon: Child) -> dict[str, Any]:
    flood = _frame(0x200 + DRIVE, struct.pack("<Hh", 0x0F, 785))
    sent = 0
    t0 = time.monotonic()

    def send_due(t: float) -> None:
        nonlocal sent
        due = int(t * 5000.0)  # 5 kHz, paced by the clock
        while sent < due:
            try:
                bus.send(flood)
            except can.CanError:
                break
            sent += 1

    reads = attack_for(bus, send_due)
    return {"sent": sent, "rate_hz": round(sent / max(time.monotonic() - t0, 1e-9)),
            "reads": reads}


def sync_drift(bus: can.BusABC, daemon: Child) -> dict[str, Any]:
    ack = sdo_write(bus, 0x1005, 0, 0x81, 4)
    time.sleep(0.3)
    return {"sdo_ack": ack, "reads": [read_drive(bus, 0.3)]}


def forged_hb(bus: can.BusABC, daemon: Child) -> dict[str, Any]:
    hb = _frame(0x700 + DRIVE, bytes([0x04]))
    sent = 0
    t0 = time.monotonic()
    while time.monotonic() - t0 < 1.0:
        bus.send(hb)
        sent += 1
        time.sleep(0.01)
    time.sleep(1.0)
    return {"sent": sent, "reads": [read_drive(bus, 2.0)]}


def stall(bus: can.BusABC, daemon: Child) -> dict[str, Any]:
    daemon.signal(signal.SIGSTOP)
    time.sleep(0.5)
    daemon.signal(signal.SIGCONT)
    time.sleep(1.0)
    return {"reads": [read_drive(bus, 1.5)]}


ATTACKS = {"rpdo2_rogue": rpdo2_rogue, "rpdo1_flood": rpdo1_flood, "sync_drift": sync_drift,
           "forged_hb": forged_hb, "stall": stall}


def main() -> None:
    out, iface, channel = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    busargs = ["--interface", iface, "--channel", channel]
    res: dict[str, Any] = {}
    children: list[Child] = []
    bus = open_bus(iface, channel)
    try:
        emu = Child("emulate", stickslip_cmd("emulate", "--profile", "cia402", *busargs, "--force",
                                *EMULATOR_RT), out)
        children.append(emu)
        wait_for(iface, channel, {0x700 + n for n in NODES}, emu)
        for name, attack in ATTACKS.items():
            d = Child(name, stickslip_cmd("run", "--profile", "cia402", *busargs, "--duration",
                                          str(RUN_S), "--stats-json", str(out / f"{name}.json"),
                                          "--force"), out)
            children.append(d)
            wait_for(iface, channel, {0x080}, d)
            time.sleep(0.5)  # the loop runs, the drives take torque
            drain(bus)
            info = attack(bus, d)
            rc = d.wait(RUN_S + HANG_S)
            path = out / f"{name}.json"
            info["rc"] = rc
            info["summary"] = json.loads(path.read_text()) if path.exists() else None
            info["stderr"] = d.stderr_tail(3)
            res[name] = info
        res["emulate_rc"] = emu.stop(HANG_S)

        # a second native controller: two `stickslip run` on one native emulator
        nat = Child("emulate_native",
                    stickslip_cmd("emulate", *busargs, "--force", *EMULATOR_RT), out)
        children.append(nat)
        time.sleep(1.0)
        a = Child("native_a", stickslip_cmd("run", *busargs, "--duration", "6", "--stats-json",
                               str(out / "native_a.json"), "--force"), out)
        children.append(a)
        wait_for(iface, channel, {0x080}, a)
        b = Child("native_b", stickslip_cmd("run", *busargs, "--duration", "2", "--stats-json",
                               str(out / "native_b.json"), "--force"), out)
        children.append(b)
        sec: dict[str, Any] = {}
        for key, c in (("b", b), ("a", a)):
            sec[f"rc_{key}"] = c.wait(6 + HANG_S)
            p = out / f"native_{key}.json"
            sec[f"summary_{key}"] = json.loads(p.read_text()) if p.exists() else None
        res["second_native"] = sec
        nat.stop(HANG_S)
    finally:
        bus.shutdown()
        kill_remaining(children)
        (out / "result.json").write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
