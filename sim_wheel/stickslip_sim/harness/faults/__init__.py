"""Faults: the fault-injecting bus, the simulated world the matrix runs in, the fault matrix
and its cross-process rows."""
