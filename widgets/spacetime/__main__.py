"""Start this tab on its own: `python -m widgets.spacetime [--profile FILE]`."""
import sys

from widgets.common.standalone import run_standalone
from widgets.spacetime.tab import SpaceTimeTab

sys.exit(run_standalone(SpaceTimeTab))
