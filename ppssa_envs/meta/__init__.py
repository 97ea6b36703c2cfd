"""The architecture-selection meta-environment (``ppssa/ArchitectureSelection-v1``)."""
