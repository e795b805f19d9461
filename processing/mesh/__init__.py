"""Meshes from organized depth maps, merged by turntable angle, ICP, PLY/STL/OBJ/TIFF export."""
