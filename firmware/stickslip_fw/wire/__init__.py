"""The wire format: the DBC codec, frames and their adapter, frame screening, the drive status
bits, and the CiA 301 (NMT) and CiA 402 (states, controlword) constants.

See docs/api.md."""

from __future__ import annotations

from stickslip_fw._exports import lazy_exports

#: public name -> the module that defines it (imported on first use, PEP 562)
_EXPORTS: dict[str, str] = {
    "CanAdapter": ".frames",
    "Codec": ".codec",
    "CodecError": ".codec",
    "Command": ".frames",
    "Feedback": ".frames",
    "FrameCodec": ".codec",
    "FrameError": ".frames",
    "Sync": ".frames",
    "Telemetry": ".frames",
}

__all__ = [
    "CanAdapter",
    "Codec",
    "CodecError",
    "Command",
    "Feedback",
    "FrameCodec",
    "FrameError",
    "Sync",
    "Telemetry",
]


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
