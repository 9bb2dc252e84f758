"""Brass gateway: the HTTP front door of the platform (data plane)."""
