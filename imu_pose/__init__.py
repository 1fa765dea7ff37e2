"""Stage one of kneestream: from mocap or raw IMU samples to the canonical joint angles.

Readers, skeleton and forward kinematics, rig mappings, the canonical pose representation and
resampling live here; later stages (``aepm``, ``fusion``, ``service``) import from this package,
never the other way round.
"""
