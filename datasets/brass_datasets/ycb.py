"""The YCB Object and Model Set as typed data: Table 5.1 of the source (Section 5.1.2).

The product ships its own copy of the table (``data/ycb_table_5_1.tsv``). Each row keeps
the table's text exactly (``mass_text``, ``dimensions_text``) next to the numbers parsed
from it, because the table mixes forms: one value (``205``), a thousands separator
(``1,131``), one value per part (``2, 2.7, 4.8``), ``N/A``, and one typo that repeats the
mass in the dimensions (``118g 80 x 82`` for the mug), which the parse skips.

Categories follow the id ranges of Section 5.1.2: food 1–18, kitchen 19–34, tools 35–52,
shape 53–67, task 68–76. An object's label (contract 11 of DESIGN.md) is its folder name;
the YCB release names folders ``<id:03d>_<slug>`` (``011_banana``), and ``find`` accepts
either form, the id, or a common prefix such as ``plastic_`` (``plastic_banana``).
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from enum import Enum
from functools import cache
from importlib import resources

from brass import NotFound, ValidationError

TABLE_RESOURCE = "ycb_table_5_1.tsv"
COLUMNS = ("id", "parts", "name", "mass_g", "dimensions_mm")
NOT_AVAILABLE = "N/A"
_PARTS_RE = re.compile(r"^\(([a-z])-([a-z])\)$")
_STRAY_MASS_RE = re.compile(r"^\d+(?:\.\d+)?g\s+")  # the mug row's "118g 80 x 82"
_NUMBER_RE = re.compile(r"^\d+(?:\.\d+)?$")
_LABEL_PREFIXES = ("plastic_",)


class YcbCategory(str, Enum):
    FOOD = "food"
    KITCHEN = "kitchen"
    TOOLS = "tools"
    SHAPE = "shape"
    TASK = "task"

    @classmethod
    def of_id(cls, object_id: int) -> YcbCategory:
        for category, (low, high) in CATEGORY_IDS.items():
            if low <= object_id <= high:
                return category
        raise ValidationError(f"YCB id {object_id}: outside the table's 1–76")


CATEGORY_IDS: dict[YcbCategory, tuple[int, int]] = {
    YcbCategory.FOOD: (1, 18),
    YcbCategory.KITCHEN: (19, 34),
    YcbCategory.TOOLS: (35, 52),
    YcbCategory.SHAPE: (53, 67),
    YcbCategory.TASK: (68, 76),
}


@dataclass(frozen=True)
class YcbObject:
    """One row of Table 5.1. ``mass_g`` has one value per item (several for the nails,
    washers and cups; none for N/A); ``dimensions_mm`` has one tuple per item."""

    id: int
    parts: tuple[str, ...]          # part letters, ('a', 'b') for "27 (a-b)"; () for none
    name: str
    category: YcbCategory
    mass_g: tuple[float, ...]
    dimensions_mm: tuple[tuple[float, ...], ...]
    mass_text: str                  # exactly as in the table
    dimensions_text: str

    @property
    def id_text(self) -> str:
        """The id as the table writes it: ``27 (a-b)``."""
        if not self.parts:
            return str(self.id)
        return f"{self.id} ({self.parts[0]}-{self.parts[-1]})"

    @property
    def slug(self) -> str:
        """``Extra-large Clamp`` → ``extra_large_clamp``."""
        return re.sub(r"[^a-z0-9]+", "_", self.name.lower()).strip("_")

    @property
    def folder_name(self) -> str:
        """The YCB release's folder name, the object's label: ``011_banana``."""
        return f"{self.id:03d}_{self.slug}"

    @property
    def mass_kg(self) -> float:
        """The mass of a single-item object, in kg."""
        if len(self.mass_g) != 1:
            raise ValidationError(f"YCB {self.id_text} {self.name!r}: the table gives "
                                  f"{self.mass_text!r}, not one mass; pass the mass explicitly")
        return self.mass_g[0] / 1000.0


def _parts(text: str, where: str) -> tuple[str, ...]:
    if not text:
        return ()
    match = _PARTS_RE.match(text)
    if not match:
        raise ValidationError(f"{where}: parts {text!r}: expected '(a-b)'")
    return tuple(chr(c) for c in range(ord(match[1]), ord(match[2]) + 1))


def _number(text: str, where: str) -> float:
    if not _NUMBER_RE.match(text):
        raise ValidationError(f"{where}: {text!r} is not a number")
    return float(text)


def parse_mass(text: str, where: str = "mass") -> tuple[float, ...]:
    """``205`` → (205,); ``1,131`` → (1131,); ``2, 2.7, 4.8`` → (2, 2.7, 4.8)."""
    if text == NOT_AVAILABLE:
        return ()
    return tuple(_number(item.replace(",", ""), where) for item in text.split(", "))


def parse_dimensions(text: str, where: str = "dimensions") -> tuple[tuple[float, ...], ...]:
    """``75 x 250`` → ((75, 250),); ``55x60, 60x62`` → ((55, 60), (60, 62))."""
    if text == NOT_AVAILABLE:
        return ()
    items = []
    for item in text.split(", "):
        item = _STRAY_MASS_RE.sub("", item)
        items.append(tuple(_number(v.strip(), where) for v in item.split("x")))
    return tuple(items)


def parse_row(row: dict[str, str]) -> YcbObject:
    where = f"YCB table row {row.get('id')!r}"
    missing = [c for c in COLUMNS if c not in row]
    if missing:
        raise ValidationError(f"{where}: missing column(s) {missing}")
    object_id = int(_number(row["id"], where))
    return YcbObject(id=object_id, parts=_parts(row["parts"], where), name=row["name"],
                     category=YcbCategory.of_id(object_id),
                     mass_g=parse_mass(row["mass_g"], f"{where} mass"),
                     dimensions_mm=parse_dimensions(row["dimensions_mm"], f"{where} dimensions"),
                     mass_text=row["mass_g"], dimensions_text=row["dimensions_mm"])


def read_table(text: str) -> list[YcbObject]:
    """Parse Table 5.1 in its tab-separated form (header ``id parts name mass_g
    dimensions_mm``)."""
    reader = csv.DictReader(text.splitlines(), delimiter="\t", quoting=csv.QUOTE_NONE)
    if tuple(reader.fieldnames or ()) != COLUMNS:
        raise ValidationError(f"YCB table: header {reader.fieldnames}, expected {list(COLUMNS)}")
    return [parse_row(row) for row in reader]


@cache
def ycb_objects() -> tuple[YcbObject, ...]:
    """The 76 objects of the shipped table, in id order."""
    text = resources.files("brass_datasets.data").joinpath(TABLE_RESOURCE).read_text("utf-8")
    return tuple(read_table(text))


def by_category(category: YcbCategory | str) -> list[YcbObject]:
    wanted = YcbCategory(category)
    return [o for o in ycb_objects() if o.category is wanted]


def find(key: str | int) -> YcbObject:
    """The object with this id (``11``, ``"27 (a-b)"``), label (``011_banana``), slug
    (``banana``) or prefixed label (``plastic_banana``)."""
    text = str(key).strip().lower()
    candidates = {text, *(text.removeprefix(p) for p in _LABEL_PREFIXES)}
    for obj in ycb_objects():
        names = {str(obj.id), obj.id_text.lower(), obj.folder_name, obj.slug}
        if candidates & names:
            return obj
    raise NotFound(f"no YCB object {key!r} in Table 5.1: give an id (1–76), a folder name "
                   "such as '011_banana' or a slug such as 'banana'")
