from widgets.spacetime.tab import SpaceTimeTab

__all__ = ["SpaceTimeTab"]
