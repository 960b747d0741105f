# ShortestPathFollower along the reference path (VLN-CE / StreamVLN); recovers from off-path states.
# STOP within goal_radius (geodesic m) of the goal; waypoints about waypoint_spacing m apart are
# passed once within waypoint_radius; turns/steps must match the simulator's.
name: shortest_path
goal_radius: 0.5
waypoint_radius: 0.75
waypoint_spacing: 2.0
forward_step: ${simulator.forward_step}
turn_angle: ${simulator.turn_angle}
# keep moving forward while the step makes >= cos(heading_tolerance) of a step's progress
# (7.5 = half a turn: the strict follower, which zig-zags on diagonal paths)
heading_tolerance: 30.0
# heading_weight (m, default 0: the nearest path segment): a segment that points against the agent's
# heading counts this much farther, so a path that doubles back is walked in order; the long-horizon
# experiment sets it (conf/experiment/long_horizon.yaml)
