"""The virtual FIRS rig (seed §3.3–3.4): rig description, objects and targets, renderer.

`description` reads a rig (TOML: tank, liquid, camera, projectors, sheet, optics) into
optics objects; `shapes` builds the mountable meshes; `target` the calibration target;
`render` turns a scene (rig + mounted object + mode + artifacts) into camera frames;
`ground_truth` writes what a simulated session knows to be true.
"""
