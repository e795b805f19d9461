"""Qt-free device layer: role protocols, plugin registry, profiles, drivers and simulators."""
