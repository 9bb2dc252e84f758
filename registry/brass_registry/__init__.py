"""Brass registry: the control plane (catalog, datasets, identities, runtimes, controller)."""
