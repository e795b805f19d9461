"""Calibration target definitions (TOML), read by `processing.calibration.targets`."""
