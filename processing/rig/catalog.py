"""What the virtual rig offers by name — built-in shapes, artifacts, calibration target kinds
— importable without the rig's geometry (pyvista, VTK): the command line's choices."""

BUILTIN_SHAPES = ("sphere", "cylinder", "goblet", "die", "cylinders", "torus")
ARTIFACTS = ("reflections", "bright_line", "particles", "needles")
TARGET_KINDS = ("dots", "chessboard")
