"""Host-side IO (numpy, opencv, yaml only): maps, sequences, TUM trajectories."""
