"""Driver layer: the one boundary between the ground station and a drone.

`base` defines the surface every backend implements (real Crazyflie over cflib, or the
simulator); `units` converts the ground station's SI values to cflib's units.
"""
