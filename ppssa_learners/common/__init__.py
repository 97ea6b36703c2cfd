"""What every learner shares: the interface, the registry, the learning loop, per-robot teams,\nactivation statistics and the selection rules with their searches."""
