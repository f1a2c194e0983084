"""Issue 22: the contact sheets of imported photos have a legend, name the photo as its owner does
(``IMG_0042.png``, not the lower-cased id ``img_0042``), and show an absent key point (not
labelled, ``[null, null, 0]``) as "no tip" under its tile, not as a marker at (0, 0); the dataset
card of an imported set counts absent key points (``extra.n_absent``).

The photos are the drawn ones of tests/fixtures/annotations.py, their files renamed to camera-style
names with capitals, a space and brackets. The ids (shard names, sample keys, the sheet's file
name) stay the sanitised lower-case berry ids docs/dataset_format.md requires.

Mutants each test was seen to fail on (one at a time, then reverted):
* the old title ``f"{pid}: {len(samples)} berries"``: the titles are the lower-cased ids;
* a given title replacing the legend (the old ``header = title or ...``): no legend in the header
  text, and the PNG's header is one line, so its size and rows differ;
* no "no tip" note in the label strip: no tip-coloured pixels under the tile whose tip is absent;
* the card without the absent row.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import straw3d.dataset.importers.build as build
from straw3d.cli import main
from straw3d.dataset.contact_sheet import (
    HEADER_H, LABEL_H, LINE_H, TIP_COLOUR, TOP_COLOUR, header_height, header_lines, header_text,
)
from straw3d.dataset.importers.records import PhotoRecord
from straw3d.dataset.manifest import load_manifest
from straw3d.dataset.torch_data import iter_samples
from straw3d.dataset.verify import verify_dataset

from fixtures.annotations import write_labelme_numbered

NAMES = {"field_a": "IMG_0042", "field_b": "DSC 0107 (Row3)"}
TILE = 128  # contact_sheet's default, as import-annotations uses it


def _renamed(src: Path, dst: Path) -> None:
    dst.mkdir(parents=True)
    for f in sorted(src.glob("*.json")):
        doc = json.loads(f.read_text())
        doc["imagePath"] = doc["imagePath"].replace(f.stem, NAMES[f.stem])  # a Windows path: ..\images\IMG_0042.png
        (dst / f"{NAMES[f.stem]}.json").write_text(json.dumps(doc))


def _near(img: np.ndarray, colour, tol: int = 40) -> int:
    return int((np.abs(img.astype(int) - colour).max(-1) <= tol).sum())


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    """The CLI import of the renamed photos (field_a's second berry has no tip); every
    contact_sheet call's samples and title recorded. Read-only."""
    tmp_path = tmp_path_factory.mktemp("import_sheet")
    write_labelme_numbered(tmp_path / "lm0", drop={"field_a.png": [(1, "3")]})
    _renamed(tmp_path / "lm0", tmp_path / "lm")
    calls = {}
    real = build.contact_sheet

    def spy(samples, out_png, **kw):
        calls[Path(out_png).stem] = (list(samples), kw.get("title"))
        return real(samples, out_png, **kw)

    out = tmp_path / "out"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(build, "contact_sheet", spy)
        assert main(["import-annotations", str(tmp_path / "lm"), "--format", "labelme", "--top", "2", "--tip", "3",
                     "--out", str(out)]) == 0
    return out, calls


def test_imported_sheet_names_the_photo_and_has_a_legend(imported):
    out, calls = imported
    assert verify_dataset(out) == []
    m = load_manifest(out)
    # The ids are berry ids ([a-z0-9_-]+): shards, keys and sheet files as before.
    assert sorted(b["id"] for b in m["berries"]) == ["dsc-0107-row3", "img_0042"]
    assert sorted(b["contact_sheet"] for b in m["berries"]) == ["contact_sheets/dsc-0107-row3.png",
                                                                "contact_sheets/img_0042.png"]
    assert sorted({s.meta["berry_id"] for s in iter_samples(out)}) == ["dsc-0107-row3", "img_0042"]
    # What a person reads keeps the photo's own name, case and all.
    titles = {k: t for k, (_, t) in calls.items()}
    assert titles == {"img_0042": "IMG_0042.png: 2 berries, id img_0042",
                      "dsc-0107-row3": "DSC 0107 (Row3).png: 2 berries, id dsc-0107-row3"}
    for pid, (samples, title) in calls.items():
        text = header_text(samples, title)
        assert text.startswith(title) and "top blue, tip yellow; hollow = hidden" in text
        # Only the sheet with an absent tip explains "no tip".
        assert ("'no tip' = not labelled (absent)" in text) == (pid == "img_0042")
        assert "no top" not in text


def test_imported_sheet_png_draws_the_header_and_the_absent_tip(imported):
    out, calls = imported
    samples, title = calls["img_0042"]
    img = cv2.cvtColor(cv2.imread(str(out / "contact_sheets" / "img_0042.png")), cv2.COLOR_BGR2RGB)
    lines = header_lines(samples, 2 * TILE, title)
    head = header_height(len(lines))
    # Two 128 px tiles: the title and the legend wrap to lines of their own, each one drawn.
    assert lines[0].startswith("IMG_0042.png") and any("hollow" in x for x in lines) and len(lines) >= 3
    assert img.shape == (head + TILE + LABEL_H, 2 * TILE, 3)
    for k in range(len(lines)):
        baseline = HEADER_H - 8 + k * LINE_H  # where contact_sheet writes line k
        band = img[baseline - 11:baseline + 3]
        assert (band.max(-1) > 150).sum() > 30, (k, lines[k])
    by_view = {s.meta["view_index"]: s for s in samples}
    assert by_view[1].meta["keypoints"]["tip"] == [None, None, 0]
    for view, s in by_view.items():
        tile = img[head:head + TILE, view * TILE:(view + 1) * TILE]
        label = img[head + TILE:head + TILE + LABEL_H, view * TILE:(view + 1) * TILE]
        assert _near(tile, TOP_COLOUR) > 0  # both tops are labelled and drawn
        if view == 1:  # the absent tip: no marker anywhere (not at 0, 0), "no tip" in yellow below
            assert _near(tile, TIP_COLOUR) == 0 and _near(label, TIP_COLOUR) > 5
        else:
            assert _near(tile, TIP_COLOUR) > 0 and _near(label, TIP_COLOUR) == 0


def test_imported_card_counts_absent_key_points(imported):
    out, _ = imported
    card = (out / "README.md").read_text()
    assert "| not labelled (absent) | top 0, tip 1 |" in card


@pytest.mark.parametrize("name, shown", [
    ("IMG_0042.JPG", "IMG_0042.JPG"), ("images/IMG_0042.JPG", "IMG_0042.JPG"),
    ("..\\images\\IMG_0042.JPG", "IMG_0042.JPG"), ("C:\\data\\DSC 0107 (Row3).jpg", "DSC 0107 (Row3).jpg"),
    ("", "photo"),
])
def test_display_name_keeps_the_photo_name(name, shown):
    photo = PhotoRecord(annotation_file=Path("a.json"), name=name)
    assert build.photo_display_name(photo, "photo") == shown
    assert build.sheet_title(photo, "photo", 1).startswith(f"{shown}: 1 berry")
