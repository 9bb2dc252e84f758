"""Data files that ship with brass_datasets: the YCB table (Table 5.1 of the source)."""
