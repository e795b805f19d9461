"""Start this tab on its own: `python -m widgets.calibration [--profile FILE]`."""
import sys

from widgets.common.standalone import run_standalone
from widgets.calibration.tab import CalibrationTab

sys.exit(run_standalone(CalibrationTab))
