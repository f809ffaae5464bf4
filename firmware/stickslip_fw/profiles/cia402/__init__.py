"""The ``cia402`` drive profile: CANopen CiA 402 drives (Maxon EPOS4) in cyclic synchronous torque.

Loop side (:class:`Cia402Profile`, frames in and out, time passed in, like the node):

* SYNC with the CiA 301 counter (1..240; the drives' 0x1019 = 240) at every tick;
* TPDO1 (0x180 + n, every SYNC): statusword 0x6041 and position actual value 0x6064
  (encoder increments, 160,000 per wheel revolution, int32 wrap). The drives sample at SYNC,
  so the sample time is the SYNC's time (no timestamp on the bus); the SYNC answered is the
  current one (feedback before it is caught by the node's receive-time check);
* RPDO1 (0x200 + n, applied at the next SYNC): controlword 0x6040 and target torque 0x6071 in
  per mille of the motor rated torque 0x6076 (read at boot), from wheel torque through the
  gear ratio and efficiency (``[drives]``);
* the statusword is mapped to the node's status bits (enabled, fault, watchdog hold = quick
  stop the drive engaged by itself, torque limited = internal limit active);
* heartbeats (0x700 + n) and EMCY (0x080 + n): a drive in FAULT, with an EMCY error pending
  (until its EMCY "error reset", code 0x0000, as CiA 301 has it), not OPERATIONAL, not
  enabled, or silent for longer than the consumer time is *down*: its wheel gets its safe
  action. A fault is reset only on request (``stickslip drives reset``), never here. A
  heartbeat saying the drive sends no PDOs (STOPPED, PRE-OPERATIONAL) while its TPDOs keep
  coming is forged (a problem, no re-boot; its heartbeats are judged by its TPDOs from then);
* the controller's own heartbeat (0x700 + ``controller_id``) every ``heartbeat_ms``; the
  drives consume it (0x1016) and quick-stop (0x6007 = 3) when it stops;
* the configuration read back in the loop (:mod:`.guard`): every PDO (4 RPDOs, 4
  TPDOs), 0x1005, 0x1006, 0x1014, 0x1016/0x1017, 0x6007, 0x605A/0x605C, 0x6060, 0x6072,
  0x6076; drift is a problem, the drive down and a quick stop by SDO at once, confirmed by
  0x6041. The RPDO and SYNC COB-IDs a drive is seen to obey are watched: a frame there from
  another node is foreign control (:meth:`Cia402Profile.foreign_frame` returns True).

Boot (:meth:`Cia402Profile.boot`, on the ``canopen`` package: network, NMT, SDO client, PDO
maps): NMT reset communication, wait for every node's boot-up, configure each node by SDO in
PRE-OPERATIONAL (every PDO but TPDO1 and RPDO1 disabled, maps cleared) and read every written
value back, NMT start, then walk the CiA 402 state
machine to OPERATION ENABLED by controlword, checked by statusword, within a timeout per step.
A node that does not answer ends the boot with one error naming it; nothing is enabled.
"""


from stickslip_fw.profiles.cia402.boot import BOOT_SDO_RETRIES, Cia402Boot
from stickslip_fw.profiles.cia402.objects import (
    ABORT_QUICK_STOP,
    MODE_MAX,
    MODE_MIN,
    PDO_NUMBERS,
    QUICK_STOP_STAY,
    RATED_TORQUE_NM,
    SYNC_COB_ID,
    SYNC_OVERFLOW,
    cia402_adapter,
    config_writes,
    default_torque_scale,
    eds_rated_torque,
    max_per_mille,
    pdo_config,
    pdo_expected,
)
from stickslip_fw.profiles.cia402.profile import Cia402Profile
from stickslip_fw.profiles.cia402.state import LOST_TICKS, TIME_BITS
from stickslip_fw.wire.emcy import error_text  # shared with the bring-up tools

__all__ = ["ABORT_QUICK_STOP", "BOOT_SDO_RETRIES", "LOST_TICKS", "MODE_MAX", "MODE_MIN",
           "PDO_NUMBERS", "QUICK_STOP_STAY", "RATED_TORQUE_NM", "SYNC_COB_ID", "SYNC_OVERFLOW",
           "TIME_BITS", "Cia402Boot", "Cia402Profile", "cia402_adapter", "config_writes",
           "default_torque_scale", "eds_rated_torque", "error_text", "max_per_mille",
           "pdo_config", "pdo_expected"]
