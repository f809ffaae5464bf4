"""Bring-up of CANopen CiA 402 drives (Maxon EPOS4) over SDO: the library behind
``stickslip drives`` (:mod:`.drives`: scan, status, reset; :mod:`.objects`: one object,
typed by the EDS; :mod:`.jog`: one wheel, limited; :mod:`.guard`: the only-master listen and
the drive's own guard of a tool). See docs/bring-up.md."""
