from widgets.waves.tab import WavesTab

__all__ = ["WavesTab"]
