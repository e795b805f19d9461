"""Workflow models: the Qt-free state and decisions of each of the studio's workflows.

A model (`CalibrationWorkflow`, `SpaceTimeWorkflow`, `WaveWorkflow`, …) holds its workflow's
explicit state (an enum), takes the user's intents as method calls, runs long work through a
`Jobs` port (the studio's task manager in the GUI, `ThreadJobs` headless and in tests) and
announces changes through `Signal`s, which a Qt tab connects to its widgets — the way napari
keeps ``components`` apart from ``_qt``. `StudioState` is the one owner of what the tabs share:
the current calibration and each camera's stream.
"""
