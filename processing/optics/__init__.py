"""Geometric and radiometric optics of the fluorescent-immersion scanner (seed §2.1, §3.3–3.4).

Pure numpy: refraction at planar interfaces (`refraction`), the pinhole camera with lens
distortion (`camera`), the galvo laser-sheet projector (`projector`), Beer–Lambert attenuation
(`beer_lambert`) and the camera sensor's noise and quantisation (`sensor`).
"""
