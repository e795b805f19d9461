"""Start this tab on its own: `python -m widgets.waves [--profile FILE]`."""
import sys

from widgets.common.standalone import run_standalone
from widgets.waves.tab import WavesTab

sys.exit(run_standalone(WavesTab))
