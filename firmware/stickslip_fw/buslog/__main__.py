"""``python -m stickslip_fw.buslog OPTIONS_JSON``: the bus logger as a child process
(:func:`stickslip_fw.buslog.record.logger_main`; the harnesses start it)."""

import sys

from stickslip_fw.buslog.record import logger_main
from stickslip_fw.runtime.entry import child_main

sys.exit(child_main(logger_main))
