"""Data files that ship with brass_datasets: the YCB table (Table 5.1 of the source) and
fifteen textured scans of YCB objects (``scans/``, CC BY 4.0; see its README)."""

from pathlib import Path

#: Folder of the shipped YCB scans: ``<label>/textured.obj``, ``textured.mtl``,
#: ``texture_map.jpg``, in metres (the layout ``brass_datasets.render.TexturedMesh.from_folder``
#: reads).
SCANS = Path(__file__).resolve().parent / "scans"


def shipped_scans() -> list[str]:
    """The labels of the shipped scans, sorted."""
    return sorted(p.name for p in SCANS.iterdir() if (p / "textured.obj").is_file())
