"""brass/cloth_disambiguation: the disambiguation phase of chapter 3 of the source."""
