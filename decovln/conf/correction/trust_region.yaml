# Paper Algorithm 1: store expert labels of states with on_path_tolerance < DM <= tau; abort beyond tau.
name: trust_region
tau: 3.0                  # metres (paper default; swept 1 / 3 / 6)
on_path_tolerance: 0.0    # the paper's 0 < DM; > 0 skips the states within this distance of the path
