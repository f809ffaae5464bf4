"""The library behind ``stickslip demo``: :mod:`.wheel` (one wheel, velocity then traction
control) and :mod:`.stairs` (three climbs of the robot), over the bus or in lockstep."""
