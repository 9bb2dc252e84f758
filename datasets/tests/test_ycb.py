"""The shipped YCB table against the source: every row of Table 5.1, value for value."""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

import pytest

from brass import NotFound, ValidationError
from brass_datasets import ycb
from brass_datasets.cli import main as datasets_main

SHARED = Path(__file__).resolve().parents[3] / "shared"
SEED = SHARED / "seed" / "benchmarks-for-cloud-robotics.txt"
SHARED_TABLE = SHARED / "data" / "ycb_table_5_1.tsv"


def _seed_rows() -> list[tuple[str, str, str, str]]:
    """Table 5.1 as printed in the source's text: (id with parts, name, mass, dimensions)."""
    rows = []
    for line in SEED.read_text().splitlines():
        cells = line.split("\t")
        if len(cells) == 4 and re.match(r"^\d+( \([a-z]-[a-z]\))?$", cells[0]):
            rows.append((cells[0], cells[1], cells[2], cells[3]))
    return rows


@pytest.mark.skipif(not SEED.exists(), reason="the source text is not beside the repository")
def test_every_row_matches_the_source_text() -> None:
    printed = _seed_rows()
    assert len(printed) == 76
    loaded = [(o.id_text, o.name, o.mass_text, o.dimensions_text) for o in ycb.ycb_objects()]
    assert loaded == printed


@pytest.mark.skipif(not SHARED_TABLE.exists(), reason="shared/ is not beside the repository")
def test_shipped_table_is_the_shared_table() -> None:
    shipped = resources.files("brass_datasets.data").joinpath(ycb.TABLE_RESOURCE).read_bytes()
    assert shipped == SHARED_TABLE.read_bytes()


def test_parsed_values() -> None:
    objects = {o.id: o for o in ycb.ycb_objects()}
    assert sorted(objects) == list(range(1, 77))
    assert objects[1].mass_g == (205.0,) and objects[1].dimensions_mm == ((75.0, 250.0),)
    assert objects[21].mass_g == (1131.0,)                     # "1,131"
    assert objects[26].mass_g == (6.2,)
    assert objects[25].dimensions_mm == ((80.0, 82.0),)        # "118g 80 x 82"
    assert objects[45].mass_g == (2.0, 2.7, 4.8)
    assert objects[45].dimensions_mm == ((4.0, 25.0), (3.0, 53.0), (4.0, 63.0))
    assert objects[60].dimensions_mm == tuple((v,) for v in (6.4, 10, 13.3, 18.8, 25.4,
                                                             37.3, 51))
    assert objects[63].mass_g == () and objects[63].dimensions_mm == ()
    assert objects[65].parts == tuple("abcdefghijk") and len(objects[65].mass_g) == 10
    assert objects[65].dimensions_mm[0] == (55.0, 60.0)
    assert objects[27].parts == ("a", "b") and objects[27].id_text == "27 (a-b)"
    assert objects[13].dimensions_mm == ((75.0,),)
    assert objects[39].dimensions_mm == ((23.0, 43.0, 2.2),)
    assert objects[11].mass_kg == pytest.approx(0.066)


def test_categories_follow_the_id_ranges() -> None:
    counts = {c: len(ycb.by_category(c)) for c in ycb.YcbCategory}
    assert counts == {ycb.YcbCategory.FOOD: 18, ycb.YcbCategory.KITCHEN: 16,
                      ycb.YcbCategory.TOOLS: 18, ycb.YcbCategory.SHAPE: 15,
                      ycb.YcbCategory.TASK: 9}
    assert [o.name for o in ycb.by_category("tools")][:3] == ["Power Drill", "Wood Block",
                                                              "Scissors"]


def test_labels_and_lookup() -> None:
    assert ycb.find(11).folder_name == "011_banana"
    assert ycb.find("plastic_banana").id == 11
    assert ycb.find("052_extra_large_clamp").name == "Extra-large Clamp"
    assert ycb.find("27 (a-b)").name == "Skillet"
    with pytest.raises(NotFound, match="no YCB object 'unobtainium'"):
        ycb.find("unobtainium")


def test_mass_of_a_multi_item_object_is_refused() -> None:
    with pytest.raises(ValidationError, match="Nails.*'2, 2.7, 4.8'"):
        _ = ycb.find(45).mass_kg


def test_malformed_tables_name_the_problem() -> None:
    with pytest.raises(ValidationError, match="header"):
        ycb.read_table("id\tname\n1\tx\n")
    with pytest.raises(ValidationError, match="row '3'.*'heavy' is not a number"):
        ycb.read_table("id\tparts\tname\tmass_g\tdimensions_mm\n3\t\tBox\theavy\t1 x 2\n")


def test_cli_lists_a_category(capsys: pytest.CaptureFixture[str]) -> None:
    assert datasets_main(["ycb", "ls", "--category", "tools"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1 + 18
    assert lines[1].split()[:3] == ["35", "Power", "Drill"]
    assert any("37 (a-b)" in line and "Scissors" in line for line in lines)
    assert all("Banana" not in line for line in lines)
