"""Memory strategies: which past frames the policy sees (uniform, recent, voxel, amr, amr_streaming)."""
