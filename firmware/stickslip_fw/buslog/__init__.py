"""Bus logs: reading and writing them (python-can's readers and writers), decoding through the
DBC, recording from a bus, and replaying a log through the controller node offline; beside
them the live tools' libraries: the monitor's table model (:mod:`.monitor`) and the tuning
client (:mod:`.tuneclient`).

See docs/tools.md."""
