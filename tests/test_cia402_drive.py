"""The CiA 402 drive emulator (stickslip_sim.drives.cia402) against a canopen master.

The master side is canopen's own (``RemoteNode``: SDO client, PDO configuration, NMT, EMCY
consumer) on a synchronous in-process loopback: its bus hands every frame to the emulator's
``handle()`` and feeds the replies to the master network's ``notify()`` at once (canopen's
SDO client only waits on a queue that ``notify`` fills). The plant is a frictionless inertia
per wheel, so the torque the drives apply is checked against ``J domega/dt``.
"""

from __future__ import annotations

import math
import struct
import threading
from collections.abc import Mapping

import can
import canopen
import pytest
from canopen.sdo import SdoAbortedError, SdoCommunicationError, SdoVariable
from stickslip_dbc import eds_path
from stickslip_fw.wire import ds402
from stickslip_fw.wire.ds402 import State, TorqueScale
from stickslip_sim.drives.cia402 import Cia402DriveEmulatorNode
from stickslip_sim.drives.model import DriveMode, DriveModel, DriveParams
from stickslip_sim.plants.base import WheelTruth

NODES = (1, 2, 3, 4, 5, 6)
SCALE = TorqueScale(rated_torque=0.177)  # 1 per mille = 0.012744 Nm at the wheel
J = 0.05  # [kg m^2]
DT = 1e-3  # [s] plant step
TICK = 0.01  # [s] SYNC period
MASTER = 127


class FreeWheels:
    """Frictionless inertias (a Plant): omega += tau dt / J, theta += omega dt; torques logged."""

    def __init__(self, nodes: tuple[int, ...] = NODES, dt: float = DT) -> None:
        self.nodes = nodes
        self.dt = dt
        self._t = 0.0
        self.steps = 0
        self._theta = dict.fromkeys(nodes, 0.0)
        self._omega = dict.fromkeys(nodes, 0.0)
        self.torques: list[tuple[float, dict[int, float]]] = []  # (step start, torques)

    @property
    def t(self) -> float:
        return self._t

    def theta(self, node: int) -> float:
        return self._theta[node]

    def omega(self, node: int) -> float:
        return self._omega[node]

    def step(self, torques: Mapping[int, float]) -> None:
        self.torques.append((self._t, dict(torques)))
        for n in self.nodes:
            self._omega[n] += torques.get(n, 0.0) * self.dt / J
            self._theta[n] += self._omega[n] * self.dt
        self.steps += 1
        self._t = self.steps * self.dt

    def truth(self, node: int) -> WheelTruth:
        return WheelTruth(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def body(self) -> None:
        return None


class Loopback:
    """The master network's bus: a frame goes to the emulator, its replies come back at once."""

    channel_info = "loopback"

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.network: canopen.Network | None = None  # the master network replies go to

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.rig.sent.append(msg)
        self.rig.deliver(self.rig.emu.handle(msg, self.rig.t), self.network)

    def shutdown(self) -> None:
        pass


class Rig:
    """Six emulated drives, a canopen master with a RemoteNode per drive, a simulated clock."""

    def __init__(self, nodes: tuple[int, ...] = NODES, params: DriveParams | None = None,
                 **kw: object) -> None:
        self.plant = FreeWheels(nodes)
        self.drives = {n: DriveModel(params, 0.0) for n in nodes}
        self.emu = Cia402DriveEmulatorNode(self.plant, self.drives, scale=SCALE, **kw)
        self.t = 0.0
        self.seen: list[can.Message] = []  # every frame the emulator sent
        self.sent: list[can.Message] = []  # every frame the master sent
        self.net = canopen.Network(Loopback(self))  # type: ignore[arg-type]
        self.nodes = {n: self.net.add_node(n, str(eds_path())) for n in nodes}
        for node in self.nodes.values():
            node.sdo.RESPONSE_TIMEOUT = 0.01  # no answer is known at once here
        self.counter = 0
        self.deliver(self.emu.power_on(0.0))

    def deliver(self, msgs: list[can.Message], net: canopen.Network | None = None) -> None:
        for m in msgs:
            self.seen.append(m)
            (net or self.net).notify(m.arbitration_id, bytearray(m.data), m.timestamp)

    def frame(self, can_id: int, data: bytes = b"", **kw: object) -> list[can.Message]:
        """Send a raw frame to the emulator now; its replies."""
        self.emu.advance_to(self.t)
        n = len(self.seen)
        self.deliver(self.emu.handle(can.Message(arbitration_id=can_id, data=data,
                                                 is_extended_id=False, **kw), self.t))
        return self.seen[n:]

    def sync(self) -> list[can.Message]:
        """SYNC with the CiA 301 counter (1..240) now; the frames it produced."""
        self.counter = self.counter % 240 + 1
        return self.frame(0x80, bytes([self.counter]))

    def wait(self, duration: float, heartbeats: bool = True) -> list[can.Message]:
        """Let ``duration`` [s] pass in 1 ms steps (heartbeats checked every step)."""
        n = len(self.seen)
        end = self.t + duration
        while self.t < end - 1e-9:
            self.t = round(self.t + DT, 9)
            self.emu.advance_to(self.t)
            if heartbeats:
                self.deliver(self.emu.heartbeats(self.t))
        return self.seen[n:]

    def run(self, duration: float) -> list[can.Message]:
        """``duration`` [s] of the master's loop without new RPDOs: a SYNC every 10 ms."""
        n = len(self.seen)
        for _ in range(round(duration / TICK)):
            self.wait(TICK)
            self.sync()
        return self.seen[n:]

    def nmt(self, cmd: int, node: int = 0) -> list[can.Message]:
        return self.frame(0x000, bytes([cmd, node]))

    def start(self) -> None:
        self.nmt(0x01)

    def _var(self, node: int, index: int, sub: int) -> SdoVariable:
        obj = self.nodes[node].sdo[index]
        return obj if isinstance(obj, SdoVariable) else obj[sub]

    def sdo_write(self, node: int, index: int, sub: int, value: int) -> None:
        self._var(node, index, sub).raw = value

    def sdo_read(self, node: int, index: int, sub: int = 0) -> int:
        return self._var(node, index, sub).raw

    def rpdo(self, node: int, cw: int, torque: int = 0) -> None:
        """RPDO1 as configured by :meth:`configure`: controlword + target torque."""
        self.frame(0x200 + node, struct.pack("<Hh", cw, torque))

    def configure(self, node: int) -> None:
        """What the cia402 master does in pre-operational (issue 9), through canopen's API."""
        r = self.nodes[node]
        r.sdo[0x6060].raw = ds402.MODE_CST
        map_pdos(r, tpdo2=(0x6077,))

    def tpdos(self, msgs: list[can.Message], cob: int) -> list[bytes]:
        return [bytes(m.data) for m in msgs if m.arbitration_id == cob]

    def statusword_of(self, msgs: list[can.Message], node: int) -> int:
        (data,) = self.tpdos(msgs, 0x180 + node)
        return struct.unpack_from("<H", data)[0]

    def enable(self, node: int) -> None:
        """Walk the state machine to OPERATION ENABLED by RPDO, one command per SYNC."""
        state = self.emu.state(node)
        for _ in range(5):
            if state is State.OPERATION_ENABLED:
                return
            self.rpdo(node, ds402.controlword_towards(state, State.OPERATION_ENABLED))
            state = ds402.state_of(self.statusword_of(self.sync(), node))
            self.wait(TICK)
        assert state is State.OPERATION_ENABLED


def map_pdos(r: canopen.RemoteNode, tpdo2: tuple[int, ...] = ()) -> None:
    """The master's PDO mapping through canopen's maps (read first, then each map cleared,
    filled, transmission type 1, enabled, saved): TPDO1 statusword + position actual, RPDO1
    controlword + target torque, and TPDO2 with ``tpdo2`` if given."""
    r.tpdo.read()
    r.rpdo.read()
    maps = [(r.tpdo[1], (0x6041, 0x6064)), (r.rpdo[1], (0x6040, 0x6071))]
    if tpdo2:
        maps.insert(1, (r.tpdo[2], tpdo2))
    for m, objects in maps:
        m.clear()
        for obj in objects:
            m.add_variable(obj)
        m.trans_type = 1
        m.enabled = True
        m.save()


def booted(**kw: object) -> Rig:
    """Six drives configured (issue 9's boot) and OPERATIONAL."""
    rig = Rig(**kw)
    for n in NODES:
        rig.configure(n)
    rig.start()
    return rig


# ---------------------------------------------------------------- EDS


def test_eds_has_the_objects_we_use() -> None:
    od = canopen.import_od(str(eds_path()), 5)
    expect = {  # index: (data type, access, PDO-mappable)
        0x1000: (7, "ro", False), 0x1001: (5, "ro", True), 0x1005: (7, "rw", False),
        0x1006: (7, "rw", False), 0x1008: (9, "const", False), 0x1014: (7, "rw", False),
        0x1017: (6, "rw", False), 0x1019: (5, "rw", False), 0x603F: (6, "ro", True),
        0x6040: (6, "rw", True), 0x6041: (6, "ro", True), 0x605A: (3, "rw", False),
        0x6007: (3, "rw", False), 0x6060: (2, "rw", True), 0x6061: (2, "ro", True),
        0x6064: (4, "ro", True), 0x6071: (3, "rw", True), 0x6072: (6, "rw", True),
        0x6076: (7, "rw", False), 0x6077: (3, "ro", True),
    }
    for index, (dt, access, mappable) in expect.items():
        v = od[index]
        assert (v.data_type, v.access_type, v.pdo_mappable) == (dt, access, mappable), hex(index)
    assert od[0x1000].default == 0x00020192
    assert od[0x1016][1].data_type == 7 and od[0x1016][1].access_type == "rw"
    assert od[0x1018][1].default == 0xFB
    assert od[0x1014].default == 0x85 and od[0x1400][1].default == 0x205
    assert od[0x1800][1].default == 0x185 and od[0x1801][1].default == 0x285
    for index in (0x1600, 0x1A00, 0x1A01):
        assert [od[index][s].data_type for s in range(9)] == [5] + [7] * 8
    assert od[0x6076].default == 177_000  # [uNm] 0.177 Nm


# ---------------------------------------------------------------- NMT


def test_boot_up_and_nmt_states() -> None:
    rig = Rig()
    boot = [(m.arbitration_id, bytes(m.data)) for m in rig.seen]
    assert boot == [(0x700 + n, b"\x00") for n in NODES]
    assert all(rig.emu.nmt_state(n) == 127 for n in NODES)
    assert all(rig.emu.state(n) is State.SWITCH_ON_DISABLED for n in NODES)
    # PDOs only in OPERATIONAL: a SYNC in pre-operational gets no TPDO
    assert rig.sync() == []
    rig.nmt(0x01, 3)
    assert [rig.emu.nmt_state(n) for n in NODES] == [127, 127, 5, 127, 127, 127]
    out = rig.sync()
    assert {m.arbitration_id for m in out} == {0x183, 0x283}  # the EDS default TPDOs
    # heartbeat shows the state
    hb = {m.arbitration_id: bytes(m.data) for m in rig.wait(0.1) if m.arbitration_id >= 0x700}
    assert hb == {0x701: b"\x7f", 0x702: b"\x7f", 0x703: b"\x05", 0x704: b"\x7f",
                  0x705: b"\x7f", 0x706: b"\x7f"}
    # stop: no SDO, no PDO
    rig.nmt(0x02, 3)
    assert rig.emu.nmt_state(3) == 4
    assert rig.sync() == []
    with pytest.raises(SdoCommunicationError):
        rig.sdo_read(3, 0x6041)
    # reset communication: boot-up, pre-operational, communication objects back to default
    rig.sdo_write(2, 0x1017, 0, 20)
    rig.sdo_write(2, 0x6060, 0, 10)
    out = rig.nmt(0x82, 2)
    assert [(m.arbitration_id, bytes(m.data)) for m in out] == [(0x702, b"\x00")]
    assert rig.sdo_read(2, 0x1017) == 100 and rig.sdo_read(2, 0x6060) == 10
    # reset node: the application objects too
    out = rig.nmt(0x81, 2)
    assert [(m.arbitration_id, bytes(m.data)) for m in out] == [(0x702, b"\x00")]
    assert rig.sdo_read(2, 0x6060) == 0
    # broadcast start; start of a stopped node
    rig.start()
    assert all(rig.emu.nmt_state(n) == 5 for n in NODES)
    rig.nmt(0x80, 0)
    assert all(rig.emu.nmt_state(n) == 127 for n in NODES)


def test_power_off_until_power_on() -> None:
    plant = FreeWheels()
    emu = Cia402DriveEmulatorNode(plant, {n: DriveModel() for n in NODES}, scale=SCALE)
    assert emu.nmt_state(1) == 0 and emu.state(1) is State.NOT_READY_TO_SWITCH_ON
    sdo = can.Message(arbitration_id=0x601, data=b"\x40\x41\x60\x00\x00\x00\x00\x00",
                      is_extended_id=False)
    assert emu.handle(sdo, 0.0) == [] and emu.heartbeats(1.0) == []
    emu.power_on(1.0)
    (reply,) = emu.handle(sdo, 1.0)
    assert reply.arbitration_id == 0x581 and reply.data[0] == 0x4B  # 2-byte expedited upload
    assert struct.unpack_from("<H", reply.data, 4)[0] & 0x4F == 0x40  # SWITCH ON DISABLED


# ---------------------------------------------------------------- SDO


def test_sdo_configuration_read_back() -> None:
    rig = Rig()
    values = {  # what issue 9's boot writes
        (0x6060, 0): 10, (0x1017, 0): 50, (0x1016, 1): MASTER << 16 | 150,
        (0x6007, 0): 3, (0x6072, 0): 800, (0x1006, 0): 10_000, (0x1019, 0): 240,
        (0x605A, 0): 6, (0x6071, 0): -123, (0x6040, 0): ds402.CW_SHUTDOWN,
        (0x1005, 0): 0x80, (0x1014, 0): 0x84,
    }
    for (index, sub), v in values.items():
        rig.sdo_write(4, index, sub, v)
    for (index, sub), v in values.items():
        assert rig.sdo_read(4, index, sub) == v, hex(index)
    assert rig.sdo_read(4, 0x6061) == 10  # modes display follows
    assert rig.sdo_read(4, 0x6076) == 177_000
    assert rig.sdo_read(4, 0x1000) == 0x00020192
    assert rig.sdo_read(4, 0x1018, 1) == 0xFB and rig.sdo_read(4, 0x1018, 4) == 4
    assert rig.emu.state(4) is State.READY_TO_SWITCH_ON  # the shutdown written by SDO
    assert rig.sdo_read(5, 0x6060) == 0  # another drive untouched
    # segmented upload (5 bytes) and segmented download
    assert rig.nodes[4].sdo[0x1008].raw == "EPOS4"
    rig.nodes[4].sdo.download(0x1006, 0, struct.pack("<I", 12_345), force_segment=True)
    assert rig.sdo_read(4, 0x1006) == 12_345


@pytest.mark.parametrize(("index", "sub", "value", "code"), [
    (0x6041, 0, 0, 0x06010002),  # read only
    (0x6007, 0, 4, 0x06090030),  # abort connection option 0..3
    (0x605A, 0, 9, 0x06090030),
    (0x1019, 0, 1, 0x06090030),  # counter overflow 0 or 2..240
    (0x1800, 2, 250, 0x06090030),  # reserved transmission type
    (0x1800, 1, 0x190, 0x06090030),  # a valid TPDO's COB-ID cannot change
    (0x1A00, 0, 1, 0x08000022),  # mapping while the PDO is valid
    (0x1A00, 1, 0x60640020, 0x08000022),
])
def test_sdo_refusals(index: int, sub: int, value: int, code: int) -> None:
    rig = Rig()
    before = rig.sdo_read(1, index, sub)
    with pytest.raises(SdoAbortedError) as exc:
        rig.sdo_write(1, index, sub, value)
    assert exc.value.code == code
    assert rig.sdo_read(1, index, sub) == before  # nothing changed


def test_sdo_unknown_object_and_bad_size() -> None:
    rig = Rig()
    with pytest.raises(SdoAbortedError) as exc:
        rig.nodes[1].sdo.upload(0x2000, 0)
    assert exc.value.code == 0x06020000
    with pytest.raises(SdoAbortedError) as exc:
        rig.nodes[1].sdo.download(0x6040, 0, b"\x06\x00\x00\x00")  # 4 bytes into a u16
    assert exc.value.code == 0x06070010


# ---------------------------------------------------------------- PDO mapping


def test_pdo_mapping_by_sdo_read_back() -> None:
    rig = Rig()
    rig.configure(2)
    fresh = canopen.RemoteNode(2, str(eds_path()))
    bus = Loopback(rig)
    net = bus.network = canopen.Network(bus)  # type: ignore[arg-type]
    net.add_node(fresh)
    fresh.sdo.RESPONSE_TIMEOUT = 0.01
    fresh.tpdo.read()
    fresh.rpdo.read()
    assert [(v.index, v.subindex, v.length) for v in fresh.tpdo[1].map] == [
        (0x6041, 0, 16), (0x6064, 0, 32)]
    assert [(v.index, v.length) for v in fresh.tpdo[2].map] == [(0x6077, 16)]
    assert [(v.index, v.length) for v in fresh.rpdo[1].map] == [(0x6040, 16), (0x6071, 16)]
    assert fresh.tpdo[1].cob_id == 0x182 and fresh.tpdo[1].enabled
    assert fresh.tpdo[1].trans_type == 1 and fresh.rpdo[1].trans_type == 1
    # and raw, as a bus log would show it
    assert [rig.sdo_read(2, 0x1A00, s) for s in range(3)] == [2, 0x60410010, 0x60640020]
    assert [rig.sdo_read(2, 0x1600, s) for s in range(3)] == [2, 0x60400010, 0x60710010]


def test_pdo_mapping_checks() -> None:
    rig = Rig()
    rig.sdo_write(1, 0x1800, 1, 0x80000181)  # disable TPDO1
    rig.sdo_write(1, 0x1A00, 0, 0)
    for entry, code in ((0x60760020, 0x06040041),  # not PDO-mappable
                        (0x60410020, 0x06040041),  # wrong length
                        (0x21000010, 0x06020000)):  # no such object
        with pytest.raises(SdoAbortedError) as exc:
            rig.sdo_write(1, 0x1A00, 1, entry)
        assert exc.value.code == code
    for s in (1, 2, 3):
        rig.sdo_write(1, 0x1A00, s, 0x60640020)
    with pytest.raises(SdoAbortedError) as exc:
        rig.sdo_write(1, 0x1A00, 0, 3)  # 96 bits
    assert exc.value.code == 0x06040042
    rig.sdo_write(1, 0x1A00, 0, 2)
    # an RPDO cannot map a read-only object
    rig.sdo_write(1, 0x1400, 1, 0x80000201)
    rig.sdo_write(1, 0x1600, 0, 0)
    with pytest.raises(SdoAbortedError) as exc:
        rig.sdo_write(1, 0x1600, 1, 0x60410010)
    assert exc.value.code == 0x06040041


def test_remapped_tpdo_honoured() -> None:
    rig = booted()
    out = rig.sync()
    for n in NODES:
        (t1,) = rig.tpdos(out, 0x180 + n)
        (t2,) = rig.tpdos(out, 0x280 + n)
        assert len(t1) == 6 and len(t2) == 2  # statusword + position; torque actual
    # remap node 5 in OPERATIONAL: TPDO1 = position only, new COB-ID, every 3rd SYNC;
    # TPDO2 disabled
    r = rig.nodes[5]
    t1 = r.tpdo[1]
    t1.clear()
    t1.add_variable(0x6064)
    t1.cob_id = 0x1A5
    t1.trans_type = 3
    t1.save()
    t2 = r.tpdo[2]
    t2.enabled = False
    t2.save()
    rig.plant._theta[5] = 1.0  # [rad] -> 160000 / 2 pi counts
    frames = [rig.sync() for _ in range(6)]
    got = [rig.tpdos(f, 0x1A5) for f in frames]
    assert [len(g) for g in got] == [0, 0, 1, 0, 0, 1]
    assert struct.unpack("<i", got[2][0])[0] == 25_464  # floor(160000 / 2 pi)
    assert all(rig.tpdos(f, 0x185) == [] and rig.tpdos(f, 0x285) == [] for f in frames)
    assert all(len(rig.tpdos(f, 0x184)) == 1 for f in frames)  # the others unchanged


def test_position_actual_wraps_int32() -> None:
    rig = Rig(params=DriveParams(count_offset=2**31 - 10))
    rig.configure(1)
    rig.start()
    (data,) = rig.tpdos(rig.sync(), 0x181)
    assert struct.unpack_from("<i", data, 2)[0] == 2**31 - 10
    rig.plant._theta[1] = 2e-3  # 50.9 counts forward: wraps past +2^31
    (data,) = rig.tpdos(rig.sync(), 0x181)
    assert struct.unpack_from("<i", data, 2)[0] == -(2**31) + 40


def test_position_sampled_at_the_sync_arrival_off_the_step_grid() -> None:
    """A SYNC ``sample_lead`` off its grid instant gives the angle extrapolated at the wheel's
    rate (the real-time emulator's host jitter, which the master cannot see); none, the
    step's own angle."""
    rig = Rig()
    rig.configure(1)
    rig.start()
    rig.plant._theta[1], rig.plant._omega[1] = 1.0, 3.0  # [rad], [rad/s]
    cpr = DriveParams().counts_per_rev
    (data,) = rig.tpdos(rig.sync(), 0x181)
    at_step = struct.unpack_from("<i", data, 2)[0]
    assert at_step == math.floor(1.0 * cpr / (2 * math.pi))  # 25464
    for lead in (250e-6, -180e-6):
        rig.emu.sample_lead = lead
        (data,) = rig.tpdos(rig.sync(), 0x181)
        rig.emu.sample_lead = 0.0
        # 3 rad/s x 250 us = 0.75 mrad = 19.1 counts; x -180 us = -13.8 counts
        assert struct.unpack_from("<i", data, 2)[0] == math.floor(
            (1.0 + 3.0 * lead) * cpr / (2 * math.pi))


# ---------------------------------------------------------------- CiA 402 state machine

WALK = [  # controlword -> the state it must produce (from SWITCH ON DISABLED)
    (ds402.CW_SWITCH_ON, State.SWITCH_ON_DISABLED),  # needs shutdown first
    (ds402.CW_SHUTDOWN, State.READY_TO_SWITCH_ON),  # 2
    (ds402.CW_SWITCH_ON, State.SWITCHED_ON),  # 3
    (ds402.CW_ENABLE_OPERATION, State.OPERATION_ENABLED),  # 4
    (ds402.CW_DISABLE_OPERATION, State.SWITCHED_ON),  # 5
    (ds402.CW_SHUTDOWN, State.READY_TO_SWITCH_ON),  # 6
    (ds402.CW_ENABLE_OPERATION, State.OPERATION_ENABLED),  # 3 + 4
    (ds402.CW_SHUTDOWN, State.READY_TO_SWITCH_ON),  # 8
    (ds402.CW_DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED),  # 7
    (ds402.CW_SHUTDOWN, State.READY_TO_SWITCH_ON),
    (ds402.CW_SWITCH_ON, State.SWITCHED_ON),
    (ds402.CW_QUICK_STOP, State.SWITCH_ON_DISABLED),  # 10
    (ds402.CW_SHUTDOWN, State.READY_TO_SWITCH_ON),
    (ds402.CW_ENABLE_OPERATION, State.OPERATION_ENABLED),
    (ds402.CW_DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED),  # 9
    (ds402.CW_SHUTDOWN, State.READY_TO_SWITCH_ON),
    (ds402.CW_ENABLE_OPERATION, State.OPERATION_ENABLED),
    (ds402.CW_QUICK_STOP, State.QUICK_STOP_ACTIVE),  # 11
    (ds402.CW_QUICK_STOP, State.QUICK_STOP_ACTIVE),  # option 6: stays
    (ds402.CW_ENABLE_OPERATION, State.OPERATION_ENABLED),  # 16
    (ds402.CW_QUICK_STOP, State.QUICK_STOP_ACTIVE),
    (ds402.CW_DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED),  # 12
]

# the state bits of the statusword (CiA 402-2), and what the emulated EPOS4 adds:
# bit 4 voltage enabled, bit 9 remote, bit 12 "drive follows" in CST operation
SW_EXACT = {
    State.SWITCH_ON_DISABLED: 0x0250,
    State.READY_TO_SWITCH_ON: 0x0231,
    State.SWITCHED_ON: 0x0233,
    State.OPERATION_ENABLED: 0x1237,
    State.QUICK_STOP_ACTIVE: 0x0217,
    State.FAULT: 0x0218,
}


def test_state_machine_walk_by_rpdo_statusword() -> None:
    rig = booted()
    prev = SW_EXACT[State.SWITCH_ON_DISABLED]
    for cw, expected in WALK:
        rig.rpdo(6, cw)
        assert rig.sdo_read(6, 0x6041) == prev  # the RPDO acts at the SYNC, not before
        out = rig.sync()
        sw = rig.statusword_of(out, 6)
        assert sw == SW_EXACT[expected], (hex(cw), expected, hex(sw))
        assert ds402.state_of(sw) is expected
        assert rig.sdo_read(6, 0x6041) == sw
        rig.wait(TICK)
        prev = sw
    assert all(rig.emu.state(n) is State.SWITCH_ON_DISABLED for n in NODES[:5])


def test_rpdo_controlword_acts_at_the_next_sync_sdo_at_once() -> None:
    rig = booted()
    rig.rpdo(1, ds402.CW_SHUTDOWN)
    assert rig.sdo_read(1, 0x6041) == SW_EXACT[State.SWITCH_ON_DISABLED]  # not yet
    rig.sync()
    assert rig.sdo_read(1, 0x6041) == SW_EXACT[State.READY_TO_SWITCH_ON]
    rig.sdo_write(1, 0x6040, 0, ds402.CW_SWITCH_ON)
    assert rig.sdo_read(1, 0x6041) == SW_EXACT[State.SWITCHED_ON]  # SDO: at once


@pytest.mark.parametrize("cw", [0x0F, 0x07, 0x06, 0x02, 0x00])
def test_fault_state_ignores_commands(cw: int) -> None:
    rig = booted()
    rig.enable(3)
    rig.deliver(rig.emu.inject_fault(3))
    rig.rpdo(3, cw)
    assert rig.statusword_of(rig.sync(), 3) == SW_EXACT[State.FAULT]


# ---------------------------------------------------------------- torque


def test_torque_scaling_applied_at_the_next_sync() -> None:
    rig = booted()
    rig.enable(2)
    rig.wait(TICK)
    theta0 = rig.plant.theta(2)
    rig.sync()  # SYNC k
    rig.rpdo(2, ds402.CW_ENABLE_OPERATION, 500)  # 500 per mille, received after SYNC k
    t_k = rig.t
    rig.wait(TICK)
    # the plant saw no torque between SYNC k and SYNC k+1
    assert all(tq.get(2, 0.0) == 0.0 for ts, tq in rig.plant.torques if ts >= t_k - 1e-9)
    assert rig.plant.theta(2) == theta0
    rig.sync()  # SYNC k+1: applied from here (and stays: no new RPDO)
    t1 = rig.t
    out = rig.run(0.1)
    tau = 500 * 0.177 * 80 * 0.9 / 1000  # [Nm] 6.372 at the wheel
    applied = [tq[2] for ts, tq in rig.plant.torques if ts >= t1 - 1e-9]
    assert len(applied) == 100 and all(a == pytest.approx(tau) for a in applied)
    assert rig.plant.omega(2) == pytest.approx(tau * 0.1 / J)
    assert rig.sdo_read(2, 0x6077) == 500  # torque actual value, per mille
    assert [struct.unpack("<h", d)[0] for d in rig.tpdos(out, 0x282)] == [500] * 10
    assert all(rig.plant.omega(n) == 0.0 for n in NODES if n != 2)


def test_max_torque_clamps_and_sets_internal_limit() -> None:
    rig = booted()
    rig.sdo_write(4, 0x6072, 0, 300)
    rig.enable(4)
    rig.rpdo(4, ds402.CW_ENABLE_OPERATION, -500)
    sw = rig.statusword_of(rig.sync(), 4)
    assert sw & ds402.SW_INTERNAL_LIMIT and ds402.state_of(sw) is State.OPERATION_ENABLED
    rig.wait(TICK)
    assert rig.plant.torques[-1][1][4] == pytest.approx(-300 * SCALE.wheel_per_mille)
    rig.rpdo(4, ds402.CW_ENABLE_OPERATION, 200)
    sw = rig.statusword_of(rig.sync(), 4)
    assert not sw & ds402.SW_INTERNAL_LIMIT
    rig.wait(TICK)
    assert rig.plant.torques[-1][1][4] == pytest.approx(200 * SCALE.wheel_per_mille)
    # the drive's own limit (DriveParams.torque_limit, 10 Nm at the wheel) sets bit 11 too
    rig.sdo_write(4, 0x6072, 0, 1000)
    rig.rpdo(4, ds402.CW_ENABLE_OPERATION, 900)  # 11.5 Nm
    assert not rig.statusword_of(rig.sync(), 4) & ds402.SW_INTERNAL_LIMIT  # not clipped yet
    rig.wait(TICK)
    assert rig.plant.torques[-1][1][4] == pytest.approx(10.0)
    assert rig.statusword_of(rig.sync(), 4) & ds402.SW_INTERNAL_LIMIT


def test_torque_only_in_cst_and_operation_enabled() -> None:
    rig = booted()
    rig.rpdo(1, ds402.CW_SHUTDOWN, 400)
    rig.sync()
    rig.rpdo(1, ds402.CW_SWITCH_ON, 400)
    rig.sync()
    rig.wait(TICK)
    assert rig.emu.state(1) is State.SWITCHED_ON and rig.plant.omega(1) == 0.0
    assert rig.drives[1].applied.enable is False  # power stage off, brake
    rig.sdo_write(1, 0x6060, 0, 0)  # not CST
    rig.rpdo(1, ds402.CW_ENABLE_OPERATION, 400)
    sw = rig.statusword_of(rig.sync(), 1)
    rig.wait(TICK)
    assert ds402.state_of(sw) is State.OPERATION_ENABLED and not sw & ds402.SW_DRIVE_FOLLOWS
    assert rig.plant.omega(1) == 0.0 and rig.drives[1].applied.mode is DriveMode.HOLD
    rig.sdo_write(1, 0x6060, 0, 10)
    rig.rpdo(1, ds402.CW_ENABLE_OPERATION, 400)
    rig.sync()
    rig.wait(TICK)
    assert rig.plant.omega(1) > 0.0


# ---------------------------------------------------------------- quick stop


def test_quick_stop_brakes_and_holds() -> None:
    rig = booted()
    rig.enable(5)
    rig.rpdo(5, ds402.CW_ENABLE_OPERATION, 800)
    rig.sync()
    rig.run(0.2)
    assert rig.plant.omega(5) > 30.0
    rig.rpdo(5, ds402.CW_QUICK_STOP, 800)  # the target torque still says 800
    sw = rig.statusword_of(rig.sync(), 5)
    assert sw == SW_EXACT[State.QUICK_STOP_ACTIVE]
    assert rig.drives[5].applied == rig.drives[5].applied.__class__(0.0, True, DriveMode.HOLD)
    for _ in range(100):  # 1 s, the drive keeps quick stop active (option 6)
        rig.wait(TICK)
        assert rig.statusword_of(rig.sync(), 5) == SW_EXACT[State.QUICK_STOP_ACTIVE]
    assert abs(rig.plant.omega(5)) < 1e-3
    theta = rig.plant.theta(5)
    rig.wait(0.5)
    assert rig.plant.theta(5) == pytest.approx(theta, abs=1e-4)  # holds
    # transition 16 back with enable operation
    rig.rpdo(5, ds402.CW_ENABLE_OPERATION, 0)
    assert ds402.state_of(rig.statusword_of(rig.sync(), 5)) is State.OPERATION_ENABLED


def test_quick_stop_by_sdo_brakes_at_once() -> None:
    rig = booted()
    rig.enable(1)
    rig.rpdo(1, ds402.CW_ENABLE_OPERATION, 700)
    rig.sync()
    rig.run(0.1)
    rig.wait(TICK / 2)
    assert rig.plant.torques[-1][1][1] == pytest.approx(700 * SCALE.wheel_per_mille)
    rig.sdo_write(1, 0x6040, 0, ds402.CW_QUICK_STOP)  # between SYNCs
    assert rig.emu.state(1) is State.QUICK_STOP_ACTIVE
    n = len(rig.plant.torques)
    rig.wait(TICK / 5)  # no SYNC yet: braking anyway
    assert len(rig.plant.torques) - n == 2
    assert all(tq[1] < 0 for _, tq in rig.plant.torques[n:])  # braking a forward wheel


def test_quick_stop_option_2_ends_in_switch_on_disabled() -> None:
    rig = booted()
    rig.sdo_write(3, 0x605A, 0, 2)
    rig.enable(3)
    rig.rpdo(3, ds402.CW_QUICK_STOP)
    assert ds402.state_of(rig.statusword_of(rig.sync(), 3)) is State.QUICK_STOP_ACTIVE
    rig.rpdo(3, ds402.CW_ENABLE_OPERATION)  # no transition 16 with option 2
    assert ds402.state_of(rig.statusword_of(rig.sync(), 3)) is State.SWITCH_ON_DISABLED
    assert rig.drives[3].applied.enable is False


# ---------------------------------------------------------------- EMCY, faults


def test_emcy_on_injected_fault_then_fault_reset() -> None:
    rig = booted()
    rig.enable(2)
    rig.rpdo(2, ds402.CW_ENABLE_OPERATION, 300)
    rig.sync()
    rig.wait(TICK)
    out = rig.emu.inject_fault(2, 0x2310)
    rig.deliver(out)
    assert [(m.arbitration_id, bytes(m.data)) for m in out] == [
        (0x082, b"\x10\x23\x03\x00\x00\x00\x00\x00")]  # code, register generic+current
    (emcy,) = rig.nodes[2].emcy.active
    assert emcy.code == 0x2310 and emcy.register == 0x03
    assert rig.emu.state(2) is State.FAULT
    assert rig.drives[2].applied.enable is False  # power stage off at once, brake on
    assert rig.sdo_read(2, 0x1001) == 0x03 and rig.sdo_read(2, 0x603F) == 0x2310
    assert rig.statusword_of(rig.sync(), 2) == SW_EXACT[State.FAULT]
    rig.rpdo(2, ds402.CW_ENABLE_OPERATION)
    assert rig.statusword_of(rig.sync(), 2) == SW_EXACT[State.FAULT]
    # fault reset: rising edge of bit 7 -> SWITCH ON DISABLED, EMCY "error reset"
    rig.rpdo(2, ds402.CW_FAULT_RESET)
    out = rig.sync()
    assert rig.statusword_of(out, 2) == SW_EXACT[State.SWITCH_ON_DISABLED]
    assert [bytes(m.data) for m in out if m.arbitration_id == 0x082] == [bytes(8)]
    assert rig.nodes[2].emcy.active == []
    assert rig.sdo_read(2, 0x1001) == 0 and rig.sdo_read(2, 0x603F) == 0
    # a second fault while bit 7 stays high: no edge, no reset
    rig.deliver(rig.emu.inject_fault(2, 0x4210))
    rig.rpdo(2, ds402.CW_FAULT_RESET)
    assert rig.statusword_of(rig.sync(), 2) == SW_EXACT[State.FAULT]
    assert rig.sdo_read(2, 0x1001) == 0x09  # generic + temperature
    rig.rpdo(2, 0)
    rig.sync()
    rig.rpdo(2, ds402.CW_FAULT_RESET)
    assert rig.statusword_of(rig.sync(), 2) == SW_EXACT[State.SWITCH_ON_DISABLED]
    # the other drives never saw any of it
    assert all(rig.emu.state(n) is State.SWITCH_ON_DISABLED for n in (1, 3, 4, 5, 6))


# ---------------------------------------------------------------- heartbeats


def master_heartbeat(rig: Rig) -> None:
    rig.frame(0x700 + MASTER, b"\x05")


@pytest.mark.parametrize(("option", "after"), [
    (3, State.QUICK_STOP_ACTIVE), (2, State.SWITCH_ON_DISABLED), (1, State.FAULT),
    (0, State.OPERATION_ENABLED)])
def test_controller_heartbeat_loss(option: int, after: State) -> None:
    rig = booted()
    rig.sdo_write(6, 0x1016, 1, MASTER << 16 | 100)
    rig.sdo_write(6, 0x6007, 0, option)
    rig.enable(6)
    rig.rpdo(6, ds402.CW_ENABLE_OPERATION, 500)
    rig.sync()
    # no monitoring before the first heartbeat: a long silence is no loss
    assert [m for m in rig.wait(0.5) if m.arbitration_id == 0x86] == []
    for _ in range(10):  # 50 ms heartbeats: no loss
        master_heartbeat(rig)
        assert [m for m in rig.wait(0.05) if m.arbitration_id == 0x86] == []
    assert rig.emu.state(6) is State.OPERATION_ENABLED
    master_heartbeat(rig)
    t_last = rig.t
    early = rig.wait(0.1)  # exactly the consumer time: not yet lost
    assert [m for m in early if m.arbitration_id == 0x86] == []
    late = rig.wait(0.002)
    emcy = [(m.timestamp, bytes(m.data)) for m in late if m.arbitration_id == 0x86]
    assert len(emcy) == 1
    ts, data = emcy[0]
    assert 0.1 < ts - t_last <= 0.102
    assert data[:3] == b"\x30\x81\x11"  # 0x8130, error register generic + communication
    assert rig.emu.state(6) is after
    if after in (State.QUICK_STOP_ACTIVE, State.SWITCH_ON_DISABLED, State.FAULT):
        assert rig.drives[6].applied.mode is DriveMode.HOLD  # braking at once
        assert rig.drives[6].applied.torque == 0.0
    if after is State.QUICK_STOP_ACTIVE:  # the warning bit tells of the error
        assert rig.statusword_of(rig.sync(), 6) == SW_EXACT[after] | ds402.SW_WARNING
    assert all(rig.emu.state(n) is State.SWITCH_ON_DISABLED for n in NODES[:5])
    assert rig.sdo_read(6, 0x603F) == 0x8130


def test_drive_heartbeat_at_the_period() -> None:
    rig = Rig()  # stored producer time: 100 ms
    times = {n: [] for n in NODES}
    for m in rig.wait(0.35):
        if 0x701 <= m.arbitration_id <= 0x706:
            assert bytes(m.data) == b"\x7f"
            times[m.arbitration_id - 0x700].append(round(m.timestamp, 6))
    assert all(times[n] == [0.1, 0.2, 0.3] for n in NODES)
    rig.sdo_write(3, 0x1017, 0, 20)  # at t = 0.35
    rig.nmt(0x01, 3)
    got = [(round(m.timestamp, 6), bytes(m.data)) for m in rig.wait(0.1)
           if m.arbitration_id == 0x703]
    assert got == [(t, b"\x05") for t in (0.37, 0.39, 0.41, 0.43, 0.45)]
    rig.sdo_write(3, 0x1017, 0, 0)  # off
    assert [m for m in rig.wait(0.3) if m.arbitration_id == 0x703] == []


def test_heartbeat_period_zero_means_none_until_configured() -> None:
    rig = Rig(heartbeat_period=0.0)
    assert [m for m in rig.wait(0.5) if m.arbitration_id >= 0x700] == []


# ---------------------------------------------------------------- SYNC, watchdog, robustness


def test_missed_syncs_from_the_counter() -> None:
    rig = booted()
    rig.sdo_write(1, 0x1019, 0, 10)
    for c in (1, 2, 3, 5, 6, 9, 10, 1, 2):
        rig.frame(0x80, bytes([c]))
    assert rig.emu.missed_syncs == 1 + 2
    assert rig.emu.syncs == 9
    rig.frame(0x80, b"")  # a SYNC without counter is still a SYNC
    assert rig.emu.syncs == 10 and rig.emu.missed_syncs == 3


def test_watchdog_does_not_fight_402() -> None:
    rig = booted()
    rig.enable(1)
    for _ in range(50):  # 0.5 s of SYNCs, RPDO only at the start
        rig.sync()
        if _ == 0:
            rig.rpdo(1, ds402.CW_ENABLE_OPERATION, 100)
        rig.wait(TICK)
    assert not rig.drives[1].timed_out  # 10x command_timeout without RPDOs
    assert rig.plant.torques[-1][1][1] == pytest.approx(100 * SCALE.wheel_per_mille)
    rig.wait(0.1)  # SYNCs stop: the DriveModel's timeout action (HOLD) as a backstop
    assert rig.drives[1].timed_out
    assert rig.plant.torques[-1][1][1] != pytest.approx(100 * SCALE.wheel_per_mille)


@pytest.mark.parametrize(("can_id", "data", "kw"), [
    (0x000, b"\x01", {}),  # NMT too short
    (0x080, b"\x01\x02", {}),  # SYNC too long
    (0x201, b"\x0f\x00", {}),  # RPDO shorter than its mapping
    (0x201, b"\x0f\x00\x00\x00\x00", {}),  # longer
    (0x601, b"\x40\x41", {}),  # SDO too short
    (0x080, b"", {"is_remote_frame": True}),
])
def test_malformed_frames_are_counted_not_raised(can_id: int, data: bytes,
                                                 kw: dict[str, bool]) -> None:
    rig = booted()
    rig.enable(1)
    before = rig.emu.dropped
    rig.frame(can_id, data, **kw)
    assert rig.emu.dropped == before + 1
    assert rig.emu.state(1) is State.OPERATION_ENABLED
    assert rig.statusword_of(rig.sync(), 1) == SW_EXACT[State.OPERATION_ENABLED]


def test_sdo_segment_without_a_transfer_is_aborted() -> None:
    rig = Rig()
    out = rig.frame(0x601, b"\x60" + bytes(7))  # upload segment, no upload started
    assert [(m.arbitration_id, m.data[0]) for m in out] == [(0x581, 0x80)]  # abort
    assert struct.unpack_from("<I", out[0].data, 4)[0] == 0x05040001
    assert rig.emu.dropped == 1
    assert rig.sdo_read(1, 0x6041) == SW_EXACT[State.SWITCH_ON_DISABLED]  # still serving


def test_rpdo_outside_operational_is_dropped() -> None:
    rig = Rig()
    rig.configure(1)
    rig.frame(0x201, struct.pack("<Hh", ds402.CW_SHUTDOWN, 0))
    rig.sync()
    assert rig.emu.dropped == 1 and rig.emu.commands == 0
    assert rig.emu.state(1) is State.SWITCH_ON_DISABLED


def test_no_threads_and_deterministic() -> None:
    def run() -> list[tuple[float, int, bytes]]:
        rig = booted()
        rig.enable(2)
        for k in range(30):
            rig.rpdo(2, ds402.CW_ENABLE_OPERATION, 10 * k)
            rig.sync()
            rig.wait(TICK)
        return [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in rig.seen]

    threads = threading.active_count()
    a = run()
    assert threading.active_count() == threads
    assert a == run()


# ------------------------------------------------ stickslip emulate --profile cia402

MS = 1_000_000


class FakeClock:
    def __init__(self) -> None:
        self.ns = 7_000_000_000

    def __call__(self) -> int:
        return self.ns


class RawScriptBus(can.BusABC):
    """Delivers scripted frames at their times [ns after the first clock reading]; records."""

    def __init__(self, clock: FakeClock, script: list[tuple[int, int, bytes]]) -> None:
        super().__init__(channel="script")
        self.clock = clock
        self.t0 = clock.ns
        self.script = sorted(script, key=lambda e: e[0])
        self.sent: list[tuple[int, int, bytes]] = []  # (ns after t0, id, data)
        self.channel_info = "script"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append((self.clock.ns - self.t0, msg.arbitration_id, bytes(msg.data)))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        limit = self.clock.ns + round((timeout or 0.0) * 1e9)
        if self.script and self.t0 + self.script[0][0] <= limit:
            t, fid, data = self.script.pop(0)
            self.clock.ns = max(self.clock.ns, self.t0 + t)
            return can.Message(arbitration_id=fid, data=data, is_extended_id=False)
        self.clock.ns = limit
        return None


def test_realtime_emulator_speaks_cia402() -> None:
    from stickslip_fw.config import default_config
    from stickslip_sim.harness.realtime import RealtimeEmulator

    script = [
        (20 * MS, 0x601, bytes.fromhex("2f6060000a000000")),  # 0x6060 = 10 (expedited)
        (25 * MS, 0x601, bytes.fromhex("2b714000f4010000")),  # no such object 0x4071
        (30 * MS, 0x000, b"\x01\x00"),  # NMT start all
    ]
    cws = [ds402.CW_SHUTDOWN, ds402.CW_SWITCH_ON, ds402.CW_ENABLE_OPERATION]
    for k in range(1, 31):  # SYNCs from 200 ms; default RPDO1 = controlword
        t = (190 + 10 * k) * MS
        script.append((t, 0x080, bytes([k])))
        if k <= 3:
            script.append((t + 2 * MS, 0x201, struct.pack("<H", cws[k - 1])))
        if k == 4:  # target torque 500 per mille by SDO
            script.append((t + 2 * MS, 0x601, bytes.fromhex("2b716000f4010000")))
    clock = FakeClock()
    bus = RawScriptBus(clock, script)
    plant = FreeWheels()
    emu = RealtimeEmulator(default_config(), bus, clock, plant=plant, profile="cia402")
    s = emu.run(0.5)
    sent = bus.sent
    assert [(t, f, d) for t, f, d in sent[:6]] == [(0, 0x700 + n, b"\x00") for n in NODES]
    sdo = [(t // MS, d[:4]) for t, f, d in sent if f == 0x581]
    assert sdo == [(20, bytes.fromhex("60606000")), (25, bytes.fromhex("80714000")),
                   (232, bytes.fromhex("60716000"))]
    # heartbeats before the first SYNC on the wall clock
    hb = [(t // MS, d) for t, f, d in sent if f == 0x701]
    assert hb[:3] == [(0, b"\x00"), (100, b"\x05"), (200, b"\x05")]  # boot-up, then 5
    sw = [struct.unpack_from("<H", d)[0] for t, f, d in sent if f == 0x181]
    assert sw[:5] == [0x0250, 0x0231, 0x0233, 0x1237, 0x1237]
    assert len(sw) == 30
    assert all(len([1 for _, f, _ in sent if f == 0x180 + n]) == 30 for n in NODES)
    # torque from the SYNC after the SDO write (5th SYNC at plant time 40 ms) to the end
    tau = 500 * SCALE.wheel_per_mille
    assert plant.omega(1) == pytest.approx(tau * (plant.t - 0.04) / J, rel=1e-6)
    assert all(plant.omega(n) == 0.0 for n in NODES[1:])
    assert s["profile"] == "cia402" and s["syncs_answered"] == 30 and s["missed_syncs"] == 0
    assert s["drives"]["1"]["cia402_state"] == "OPERATION_ENABLED"
    assert s["drives"]["2"]["cia402_state"] == "SWITCH_ON_DISABLED"
    assert s["drives"]["1"]["nmt_state"] == 5


@pytest.mark.slow
def test_realtime_boot_with_a_canopen_master_on_a_virtual_bus() -> None:
    """Wall clock, threads: canopen's master (notifier thread) boots the six emulated drives
    as issue 9 describes, walks them to OPERATION ENABLED by PDO, then stops its heartbeat."""
    import time
    import uuid

    from stickslip_fw.config import default_config
    from stickslip_sim.harness.realtime import RealtimeEmulator

    channel = f"emu402-{uuid.uuid4().hex}"
    net = canopen.Network()
    boots: set[int] = set()
    for n in NODES:
        net.subscribe(0x700 + n, lambda i, d, t: boots.add(i - 0x700) if d[0] == 0 else None)
    nodes = {n: net.add_node(n, str(eds_path())) for n in NODES}
    for r in nodes.values():
        r.sdo.RESPONSE_TIMEOUT = 2.0  # a loaded machine
    net.connect(interface="virtual", channel=channel, receive_own_messages=False)
    ebus = can.Bus(interface="virtual", channel=channel)
    emu = RealtimeEmulator(default_config(), ebus, profile="cia402")
    stop = threading.Event()
    runner = threading.Thread(target=emu.run, kwargs={"stop_event": stop}, daemon=True)
    ticker: threading.Thread | None = None
    hb = None
    try:
        runner.start()
        deadline = time.monotonic() + 5
        while len(boots) < 6 and time.monotonic() < deadline:  # power-on boot-up frames
            time.sleep(0.005)
        assert boots == set(NODES)
        boots.clear()
        net.nmt.state = "RESET COMMUNICATION"
        while len(boots) < 6 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert boots == set(NODES)
        for r in nodes.values():
            r.sdo[0x6060].raw = ds402.MODE_CST
            r.sdo[0x1016][1].raw = MASTER << 16 | 150
            r.sdo[0x6007].raw = 3
            r.sdo[0x1019].raw = 240
            map_pdos(r)
            assert r.sdo[0x6060].raw == 10 and r.sdo[0x1A00][2].raw == 0x60640020
        net.nmt.state = "OPERATIONAL"
        hb = net.send_periodic(0x700 + MASTER, b"\x05", 0.05)

        def sync_loop() -> None:
            k = 0
            while not stop.is_set():
                k = k % 240 + 1
                net.send_message(0x80, bytes([k]))
                time.sleep(TICK)

        ticker = threading.Thread(target=sync_loop, daemon=True)
        ticker.start()
        states: dict[int, State] = {}
        for _ in range(100):
            for n, r in nodes.items():
                if r.tpdo[1].wait_for_reception(0.5) is None:
                    continue
                states[n] = ds402.state_of(r.tpdo[1]["Statusword"].raw)
                r.rpdo[1]["Controlword"].raw = ds402.controlword_towards(
                    states[n], State.OPERATION_ENABLED)
                r.rpdo[1]["Target torque"].raw = 0
                r.rpdo[1].transmit()
            if len(states) == 6 and set(states.values()) == {State.OPERATION_ENABLED}:
                break
        assert set(states.values()) == {State.OPERATION_ENABLED}, states
        emcys = []
        nodes[4].emcy.add_callback(emcys.append)
        hb.stop()
        hb = None
        deadline = time.monotonic() + 3
        while not emcys and time.monotonic() < deadline:
            time.sleep(0.01)
        assert [e.code for e in emcys] == [0x8130]
        time.sleep(0.1)
        assert all(emu.node.state(n) is State.QUICK_STOP_ACTIVE for n in NODES)
    finally:
        if hb is not None:
            hb.stop()
        stop.set()
        runner.join(5)
        if ticker is not None:
            ticker.join(2)
        net.disconnect()
        ebus.shutdown()
    s = emu.summary()
    assert s["dropped"] == 0 and s["emcys_sent"] == 6
    assert s["missed_syncs"] == s["syncs_ignored"]  # only those the RT filter dropped


# ---------------------------------------------------------------- the attacks are real (issue 24)

def test_rpdo2_enabled_by_sdo_commands_the_drive_after_rpdo1() -> None:
    """As on an EPOS4: RPDO2 (0x1401/0x1601) can be mapped and enabled by SDO on any COB-ID;
    with sync type 1 it is written at the next SYNC after RPDO1, so its 0x6071 wins."""
    rig = booted()
    rig.enable(2)
    for index, sub, value in ((0x1401, 1, 0x80000302), (0x1601, 0, 0), (0x1601, 1, 0x60710010),
                              (0x1601, 0, 1), (0x1401, 2, 1), (0x1401, 1, 0x240)):
        rig.sdo_write(2, index, sub, value)
    rig.sync()
    rig.rpdo(2, ds402.CW_ENABLE_OPERATION, 0)  # the master: 0 per mille
    rig.frame(0x240, struct.pack("<h", 700))  # the rogue, after it in the same period
    rig.wait(TICK)
    rig.sync()
    rig.wait(TICK)  # (applied over the plant's steps from that SYNC)
    assert rig.sdo_read(2, 0x6071) == 700 and rig.sdo_read(2, 0x6077) == 700
    assert rig.emu.state(2) is State.OPERATION_ENABLED


def test_sync_cob_id_moves_what_the_drive_listens_to() -> None:
    """0x1005 = 0x81: the drive no longer answers SYNC 0x080 (its TPDO1 stops), it answers
    0x081; 0x1005 = 0x80 again restores it."""
    rig = booted()
    assert rig.tpdos(rig.sync(), 0x182)
    rig.sdo_write(2, 0x1005, 0, 0x81)
    rig.wait(TICK)
    out = rig.sync()
    assert not rig.tpdos(out, 0x182) and rig.tpdos(out, 0x181)  # deaf; the others answer
    rig.wait(TICK)
    assert rig.tpdos(rig.frame(0x81), 0x182)
    rig.sdo_write(2, 0x1005, 0, 0x80)
    rig.wait(TICK)
    assert rig.tpdos(rig.sync(), 0x182)


def test_every_pdo_of_an_epos4_exists() -> None:
    """4 RPDOs and 4 TPDOs, the unused ones disabled by default; 0x605C is there."""
    od = canopen.import_od(str(eds_path()), 2)
    for comm, base in ((0x1400, 0x200), (0x1401, 0x300), (0x1402, 0x400), (0x1403, 0x500),
                       (0x1800, 0x180), (0x1801, 0x280), (0x1802, 0x380), (0x1803, 0x480)):
        assert comm in od and comm + 0x200 in od, hex(comm)
        assert od[comm][1].default & 0x7FF == base + 2
    assert od[0x605C].data_type == 3 and od[0x605C].access_type == "rw"
