"""The atomic output files, under their former name: the module is :mod:`stickslip_fw.files`
(below both the config and the runtime, so the config never imports the runtime). Kept for the
importers of this name (the stairs code, the figures)."""

from stickslip_fw.files import (
    AtomicFile,
    OutputFileError,
    check_target,
    replace_atomic,
    write_atomic,
    write_via,
)

__all__ = ["AtomicFile", "OutputFileError", "check_target", "replace_atomic", "write_atomic",
           "write_via"]
