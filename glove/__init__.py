"""The glove itself: parameters, RCHM kinematics, synthesis, meshes, protocol, devices.

This layer imports no MuJoCo, torch or viser: everything above builds on it.
"""
