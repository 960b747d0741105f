"""Episode datasets: R2R-/RxR-style generation on a simulator's scenes, long-horizon stitching and
real VLN-CE json.gz files."""
