"""The drive side of each drive protocol: the drive model (encoder, timestamps, command timing,
watchdog) and the emulator nodes (native, CiA 402) that put a plant on the bus, paired with the
firmware's profiles in :mod:`stickslip_sim.drives.protocol`."""
