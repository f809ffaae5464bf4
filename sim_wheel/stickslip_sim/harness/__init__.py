"""Harnesses that run the firmware against the plants: lockstep (in-process, simulated clock),
real time (the emulator process), the fault bus and fault matrix, the soak, the process
launcher and private network namespaces."""
