"""A contact sheet: a berry's views in a grid with the key points drawn, for a human to look at."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from straw3d import atomic
from straw3d.dataset.sample import Sample
from straw3d.errors import InputError

# RGB. Distinct from fruit red and calyx green, and from each other for colour-blind readers.
TOP_COLOUR = (0, 200, 255)   # cyan-blue
TIP_COLOUR = (255, 220, 0)   # yellow
PICK_COLOUR = (255, 255, 255)  # the picking point on the peduncle (scenes with a stem), white
LABEL_H = 18
HEADER_H = 24  # the header's first line; a header wider than the sheet wraps, LINE_H per further line
LINE_H = 16
FONT = cv2.FONT_HERSHEY_SIMPLEX
HEADER_SCALE = 0.45
LABEL_SCALE = 0.34
KEYPOINTS_DRAWN = (("top", TOP_COLOUR), ("tip", TIP_COLOUR), ("picking_point", PICK_COLOUR))


def absent_keypoints(sample: Sample) -> list[str]:
    """Names of the sample's absent key points (``[null, null, 0]``: a photo's unlabelled point)."""
    kps = sample.meta.get("keypoints", {})
    return [name for name, _ in KEYPOINTS_DRAWN if name in kps and kps[name][0] is None]


def legend(samples: list[Sample]) -> str:
    """What the markers mean, for the sheet's header; the scene and absent-point parts only when
    some sample has them."""
    text = "top blue, tip yellow; hollow = hidden"
    if any("keypoint_status" in s.meta for s in samples):
        text += ", crossed = occluded, white = picking point"
    absent = {n for s in samples for n in absent_keypoints(s)}
    if absent:
        names = [n for n, _ in KEYPOINTS_DRAWN if n in absent]
        text += "; " + ", ".join(f"'no {n}'" for n in names) + " = not labelled (absent)"
    return text


def _title(samples: list[Sample], title: str | None) -> str:
    if title is None:
        berries = sorted({str(s.meta.get("berry_id", "?")) for s in samples})
        title = f"{', '.join(berries)}: {len(samples)} views"
    return title


def header_text(samples: list[Sample], title: str | None = None) -> str:
    """The sheet's header: ``title`` (default ``<berry ids>: <n> views``) and the :func:`legend`."""
    return f"{_title(samples, title)}  ({legend(samples)})"


def _text_w(text: str, scale: float) -> int:
    return cv2.getTextSize(text, FONT, scale, 1)[0][0]


def wrap(text: str, width: int, scale: float = HEADER_SCALE) -> list[str]:
    """``text`` in lines that fit ``width`` px (words kept whole unless one alone is too wide)."""
    lines: list[str] = []
    line = ""
    for word in text.split(" "):
        trial = f"{line} {word}" if line else word
        if _text_w(trial, scale) <= width:
            line = trial
            continue
        if line:
            lines.append(line.rstrip())
        while len(word) > 1 and _text_w(word, scale) > width:  # a long file name: cut it
            n = len(word) - 1
            while n > 1 and _text_w(word[:n], scale) > width:
                n -= 1
            # Where it reads best, if not too early: before a "." or "(", after a "_" or "-".
            at = max([word.rfind(c, 0, n) for c in ".("] + [word.rfind(c, 0, n - 1) + 1 for c in "_-"])
            n = at if at >= max(1, n // 2) else n
            lines.append(word[:n])
            word = word[n:]
        line = word
    if line or not lines:
        lines.append(line)
    return lines


def header_lines(samples: list[Sample], width: int, title: str | None = None) -> list[str]:
    """The header as drawn on a sheet ``width`` px wide: :func:`header_text` on one line where it
    fits, else the title and then the legend, each wrapped to the width."""
    return [line for line, _ in _header(samples, width, title)]


def _header(samples: list[Sample], width: int, title: str | None) -> list[tuple[str, bool]]:
    """(line, is_title) pairs of :func:`header_lines`."""
    one = header_text(samples, title)
    if _text_w(one, HEADER_SCALE) <= width - 8:
        return [(one, True)]
    return ([(line, True) for line in wrap(_title(samples, title), width - 8)]
            + [(line, False) for line in wrap(legend(samples), width - 8)])


def header_height(n_lines: int) -> int:
    return HEADER_H + (max(1, n_lines) - 1) * LINE_H


def _tile(sample: Sample, tile: int) -> np.ndarray:
    img = np.ascontiguousarray(sample.rgb)
    h, w = img.shape[:2]
    scale = tile / float(max(h, w))
    img = cv2.resize(img, (tile, tile), interpolation=cv2.INTER_AREA) if scale != 1 else img.copy()
    r = max(2, tile // 40)
    kps = sample.meta.get("keypoints", {})
    status = sample.meta.get("keypoint_status") or {}
    for name, colour in KEYPOINTS_DRAWN:
        if name not in kps or kps[name][0] is None:  # absent: no position to draw; the label says "no <name>"
            continue
        u, v, visible = kps[name]
        # Pixel centres are integers, so (u + 0.5) * scale - 0.5 maps a centre to the tile's centre.
        c = (int(round((u + 0.5) * scale - 0.5)), int(round((v + 0.5) * scale - 0.5)))
        if visible:
            cv2.circle(img, c, r, colour, -1, cv2.LINE_AA)
            cv2.circle(img, c, r, (0, 0, 0), 1, cv2.LINE_AA)
        else:
            cv2.circle(img, c, r + 1, colour, max(1, r // 2), cv2.LINE_AA)
            if status.get(name) == "occluded":  # hidden by a leaf, berry or stem: crossed out
                d = r + 1
                cv2.line(img, (c[0] - d, c[1] - d), (c[0] + d, c[1] + d), colour, 1, cv2.LINE_AA)
                cv2.line(img, (c[0] - d, c[1] + d), (c[0] + d, c[1] - d), colour, 1, cv2.LINE_AA)
    return img


def _label(sample: Sample, width: int) -> np.ndarray:
    strip = np.full((LABEL_H, width, 3), 32, np.uint8)
    a = sample.meta.get("angles_deg")
    if a is None:  # a photo crop: no pose to show
        text = f"{sample.meta.get('view_index', '?')} {'masked' if sample.meta.get('masked') else 'unmasked'}"
    else:
        text = f"{sample.meta.get('view_index', '?')} phi{a.get('phi', float('nan')):.0f} th{a.get('theta', float('nan')):.0f}"
        if "occluded_fraction" in sample.meta:
            text += f" occ{100 * sample.meta['occluded_fraction']:.0f}%"
    cv2.putText(strip, text, (3, LABEL_H - 5), FONT, LABEL_SCALE, (230, 230, 230), 1, cv2.LINE_AA)
    # An absent key point (not labelled): named at the right, in its colour, as it has no position.
    x = width - 3
    for name in reversed(absent_keypoints(sample)):
        note = f"no {name}"
        x -= _text_w(note, LABEL_SCALE)
        cv2.putText(strip, note, (max(x, 3 + _text_w(text, LABEL_SCALE) + 4), LABEL_H - 5), FONT, LABEL_SCALE,
                    dict(KEYPOINTS_DRAWN)[name], 1, cv2.LINE_AA)
        x -= 6
    return strip


def contact_sheet(samples: list[Sample], out_png, cols: int = 12, tile: int = 128, title: str | None = None) -> Path:
    """Write a grid of ``samples`` (``cols`` per row, ``tile`` px each) to ``out_png`` atomically.

    Top key point cyan-blue, tip yellow; filled when visible, hollow when hidden. Each tile is
    labelled ``<view> phi<φ> th<θ>`` in degrees. Samples rendered with a scene show their
    occluders (they are in the rgb), the picking point in white, an occluded key point crossed
    out, and ``occ<percent>`` (the occluded fraction) in the label. A photo crop's absent key point
    (not labelled, ``[null, null, 0]``) has no position and is not drawn: its tile's label says
    ``no tip`` (or ``no top``) in that point's colour. The header is ``title`` (default
    ``<berry ids>: <n> views``) followed by the legend (:func:`header_text`), wrapped to the
    sheet's width. The PNG is ``cols * tile`` wide (fewer columns when there are fewer samples) and
    ``header_height(len(header_lines(samples, width, title))) + rows * (tile + LABEL_H)`` high
    (``HEADER_H`` for a one-line header).
    """
    if not samples:
        raise InputError(out_png, "no samples to draw a contact sheet from")
    if cols < 1 or tile < 8:
        raise InputError(out_png, f"cols must be >= 1 and tile >= 8, got cols={cols}, tile={tile}")
    samples = sorted(samples, key=lambda s: s.key)
    ncols = min(cols, len(samples))
    rows = math.ceil(len(samples) / ncols)
    cell_h = tile + LABEL_H
    lines = _header(samples, ncols * tile, title)
    head_h = header_height(len(lines))
    sheet = np.zeros((head_h + rows * cell_h, ncols * tile, 3), np.uint8)
    for k, (line, is_title) in enumerate(lines):  # a legend on lines of its own in grey, under the title
        cv2.putText(sheet, line, (4, HEADER_H - 8 + k * LINE_H), FONT, HEADER_SCALE,
                    (255, 255, 255) if is_title else (200, 200, 200), 1, cv2.LINE_AA)
    for i, s in enumerate(samples):
        r, c = divmod(i, ncols)
        y, x = head_h + r * cell_h, c * tile
        sheet[y:y + tile, x:x + tile] = _tile(s, tile)
        sheet[y + tile:y + cell_h, x:x + tile] = _label(s, tile)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    if not ok:
        raise InputError(out_png, "OpenCV could not encode the contact sheet")
    atomic.write_bytes(out_png, buf.tobytes())
    return Path(out_png)
