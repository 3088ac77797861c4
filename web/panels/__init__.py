"""GUI panels of the 3D view: shared read-only displays and per-client controls."""
