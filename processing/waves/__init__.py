"""Wave-synthesis model of the water-wave reflectance display (seed ch. 5, appendix A).

Pure functions: the capillary–gravity dispersion relation and the chain from a target Ward
roughness to audio amplitudes (`physics`, `synthesis`), slope and reflection-angle
distributions (`distributions`), the frequency-set checker (`frequencies`), actuator profiles
(`actuators`) and the measurements that check a rendered signal (`analysis`).
"""
