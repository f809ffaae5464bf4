"""Bus logs: reading and writing them (python-can's readers and writers), decoding through the
DBC, recording from a bus, and replaying a log through the controller node offline.

See docs/tools.md."""
