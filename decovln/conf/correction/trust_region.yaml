# Paper Algorithm 1: store expert labels of states with on_path_tolerance < DM <= tau; abort beyond tau.
name: trust_region
tau: 3.0                  # metres (paper default; swept 1 / 3 / 6)
on_path_tolerance: 0.1    # DM at or below this counts as on the path (2 grid cells, < half a forward step)
