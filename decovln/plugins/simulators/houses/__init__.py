"""Procedural PyBullet houses: the embedded benchmark's simulator (``@SIMULATORS.register("houses")``).

``layout`` makes a seeded ``HouseSpec`` (rooms, doorways, furniture), ``render`` builds it in
pybullet and renders egocentric frames, ``navgrid`` holds the occupancy grid and geodesic fields,
``env`` is the gymnasium environment (also ``gymnasium.make("DecoVLN/Houses-v0")``).
"""
