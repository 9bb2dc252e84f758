"""The five task protocols of the source (Section 5.4.2), one JSON file each, written in
the schema of ``brass_datasets.protocol``."""
