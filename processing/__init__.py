"""Qt-free, device-free numerics and file formats."""
