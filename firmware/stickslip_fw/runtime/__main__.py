"""``python -m stickslip_fw.runtime OPTIONS_JSON``: the controller daemon as a child process
(:func:`stickslip_fw.runtime.entry.daemon_main`; the harnesses start it)."""

import sys

from stickslip_fw.runtime.entry import child_main, daemon_main

sys.exit(child_main(daemon_main))
