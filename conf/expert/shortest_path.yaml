# ShortestPathFollower along the reference path (VLN-CE / StreamVLN); recovers from off-path states.
name: shortest_path
