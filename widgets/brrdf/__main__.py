"""Start this tab on its own: `python -m widgets.brrdf [--profile FILE]`."""
import sys

from widgets.common.standalone import run_standalone
from widgets.brrdf.tab import BrrdfTab

sys.exit(run_standalone(BrrdfTab))
