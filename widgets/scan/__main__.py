"""Start this tab on its own: `python -m widgets.scan [--profile FILE]`."""
import sys

from widgets.common.standalone import run_standalone
from widgets.scan.tab import ScanTab

sys.exit(run_standalone(ScanTab))
