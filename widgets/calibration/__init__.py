from widgets.calibration.tab import CalibrationTab

__all__ = ["CalibrationTab"]
