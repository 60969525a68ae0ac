"""The collaboration study: seeded sweeps of closed-loop runs over policies and scenario
variations (`sweep`), on a local process pool or Ray, and their report (`report`)."""
