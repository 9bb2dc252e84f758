"""brass/cloth_reconfigure: the reconfiguration phase of chapter 3 of the source."""
