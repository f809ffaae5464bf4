"""The drive emulator speaking CANopen: six Maxon EPOS4 (CiA 301 + CiA 402, CST) slaves.

Same shape as :class:`~stickslip_sim.drives.native.DriveEmulatorNode` (and the same
:class:`~stickslip_sim.drives.protocol.DriveNode`): a pure node, messages in
(:meth:`Cia402DriveEmulatorNode.handle`), messages out, time passed in, deterministic, no
threads, no bus. One :class:`~stickslip_sim.drives.model.DriveModel` per node id in front of one
plant (a :class:`~stickslip_sim.drives.model.DriveBank`), and per node a canopen ``LocalNode`` with
the object dictionary of ``dbc/stickslip_dbc/epos4.eds``. canopen runs without threads: its
``Network`` gets a list-backed bus whose ``send()`` appends to the outbox that ``handle()``
returns, and received SDO requests are fed to it with ``network.notify``; NMT, heartbeat, SYNC,
PDO and EMCY are done here (canopen's slave side would start periodic tasks on a real bus).

One module per service, composed by :mod:`.node`: :mod:`.nmt`, :mod:`.sdo` (server checks and
write hooks), :mod:`.pdo` (mapping, RPDO, TPDO, routing), :mod:`.heartbeat` (producer and
consumer), :mod:`.emcy`, :mod:`.state_machine` (CiA 402, on the firmware's
:mod:`stickslip_fw.wire.ds402` table); :mod:`.slave` is the canopen ``LocalNode`` of one drive.

What a drive does (``n`` is its node id):

* **NMT** (COB-ID 0): reset node (0x81: application and communication objects back to their
  defaults, CiA 402 state SWITCH ON DISABLED, faults cleared) and reset communication (0x82:
  objects 0x1000-0x1FFF only) send the boot-up frame (0x700+n, data 0x00) and enter
  PRE-OPERATIONAL; start (0x01) enters OPERATIONAL and (re)reads the PDO configuration from
  the object dictionary; stop (0x02) STOPPED (no SDO, no PDO, no EMCY); 0x80 PRE-OPERATIONAL.
  PDOs are sent and received only in OPERATIONAL. Stop and reset communication while the
  drive is enabled trigger the abort connection option (0x6007), as CiA 402 says.
  Before :meth:`~Cia402DriveEmulatorNode.power_on` a drive is off and silent.
* **SDO server** (0x600+n / 0x580+n): canopen's (expedited and segmented). Values are
  checked: read-only objects, sizes, ranges (0x6007 0..3, 0x605A 0..8, 0x1019 0 or 2..240,
  PDO transmission types 0..240, 254, 255), and PDO mapping as CiA 301 has it: a mapping
  is changed only while its PDO is disabled (COB-ID bit 31) and with sub 0 = 0 (else abort
  0x08000022), entries must be PDO-mappable objects of the right direction and size
  (0x06040041), at most 64 bits (0x06040042); a valid PDO's COB-ID cannot change (0x06090030).
* **Heartbeat producer** (0x700+n, NMT state byte) every 0x1017 ms, from boot-up; the
  stored (power-on) value is ``heartbeat_period``. **Consumer** (0x1016 sub 1 = node id << 16
  | time ms): monitoring starts at the first heartbeat of that node received after 0x1016 was
  set; no heartbeat for longer than the time -> EMCY 0x8130, error register bit 4, and the
  abort connection option 0x6007 (0 none, 1 fault, 2 disable voltage, 3 quick stop). A
  heartbeat coming back re-arms the monitoring (and, outside FAULT, clears the error).
* **SYNC** (0x1005, default 0x80), 0 or 1 byte (CiA 301 counter, wraps at 0x1019, 240 if
  0x1019 is 0): counter gaps count ``missed_syncs``. At a SYNC, in order: the synchronous
  RPDOs received since the previous SYNC are written to the object dictionary (a controlword
  runs the state machine); each drive's setpoint is set from its state (below); every drive
  samples the plant and applies its setpoint (:meth:`DriveBank.sync`), so a target torque
  received after SYNC k-1 acts from SYNC k on, the one-tick delay of the native drives; then
  the TPDOs with transmission type 1..240 go out every n-th SYNC (counted per TPDO from NMT
  start or from its last reconfiguration), type 0 when their data changed. TPDOs of type
  254/255 go out when their data changed, checked after every received frame (inhibit time
  and event timer are not modelled); RPDOs of type 254/255 are written at once.
* **CiA 402** (:func:`stickslip_fw.wire.ds402.transition`): every controlword written (by
  SDO, or by an RPDO at its SYNC) is one command; fault reset acts on the rising edge of bit
  7. The setpoint: OPERATION ENABLED in mode 10 (CST): target torque 0x6071 [per mille of
  rated] clamped to +-0x6072 (statusword bit 11 internal limit while clamped, or when the
  drive's own torque limit clipped since the previous SYNC) and converted to wheel torque by
  the :class:`~stickslip_fw.wire.ds402.TorqueScale`; OPERATION ENABLED in another mode and
  QUICK STOP ACTIVE: power stage on, brake then hold (DriveMode.HOLD); every other state
  (also FAULT): power stage off, holding brake (disabled = HOLD, as the native drives).
  A change to a braking setpoint between SYNCs (quick stop or disable by SDO, a fault, a lost
  heartbeat) acts at once (:meth:`DriveModel.apply_now`); torque starts only at a SYNC.
  With 0x605A = 0..4 a quick stop ends in SWITCH ON DISABLED at the next SYNC; with 5..8 the
  drive stays in QUICK STOP ACTIVE, and an enable operation written then (transition 16)
  re-enables it: a master that sees QUICK STOP ACTIVE must stop writing enable operation.
* **Units**: 0x6064 position actual value = the DriveModel's encoder count (increments,
  int32 wrap; sampled at SYNC reception, see ``sample_lead``); 0x6077 torque actual value =
  the torque applied in the latest plant step, in per mille; 0x6076 is in uNm as on an
  EPOS4 (its default 177000 = 0.177 Nm); the scale used is the ``scale`` argument (the
  emulator does not re-derive it from 0x6076).
* **EMCY** (0x1014, default 0x080+n; error code u16, error register u8, 5 zero bytes):
  :meth:`~Cia402DriveEmulatorNode.inject_fault` -> FAULT (0x603F = code, 0x1001 = generic +
  the code's class bit) until a fault reset, which clears them and sends the EMCY "error
  reset" (code 0).
* **The DriveModel's watchdog** is fed with the drive's setpoint at every SYNC: it does not
  fire while SYNCs come (losing the RPDOs alone keeps the last target torque, as on an EPOS4:
  controller loss is the heartbeat consumer's job) and engages its timeout action (HOLD)
  ``command_timeout`` after SYNCs stop, as a backstop for a master that stopped sending SYNC
  (a real drive in CST would report a sync error; not modelled).
"""

from __future__ import annotations

from stickslip_sim.drives.cia402.emcy import EMCY_COMMUNICATION, EMCY_HEARTBEAT
from stickslip_sim.drives.cia402.node import Cia402DriveEmulatorNode

__all__ = ["EMCY_COMMUNICATION", "EMCY_HEARTBEAT", "Cia402DriveEmulatorNode"]
