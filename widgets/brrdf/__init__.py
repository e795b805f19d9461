from widgets.brrdf.tab import BrrdfTab

__all__ = ["BrrdfTab"]
