"""Small PyReconstruct ``.jser`` files for the tests, in both layouts.

``series_data`` builds the ``{"series", "sections"}`` layout;
``file_mapping`` turns it into the older mapping of file names
(``"NAME.ser"`` with ``"sections"`` listing the file names, and
``"NAME.0"``, ``"NAME.1"``, ...), the way PyReconstruct's ``openJser``
reads it back.
"""

from __future__ import annotations

import copy
import json
import math


def trace(x, y, closed=True, color=(255, 0, 0)):
    """A trace in PyReconstruct's list form (without history)."""
    return [list(x), list(y), list(color), closed, False, False, ["none", "none"], []]


def section(tforms, contours, thickness=0.05, mag=0.00254):
    """A section dict with PyReconstruct's usual keys."""
    return {
        "src": "",
        "brightness": 0,
        "contrast": 0,
        "mag": mag,
        "align_locked": True,
        "tforms": {name: list(map(float, t)) for name, t in tforms.items()},
        "thickness": thickness,
        "contours": {name: [list(t) for t in items] for name, items in contours.items()},
        "calgrid": False,
    }


def _polygon(cx, cy, r, n, turn):
    return (
        [cx + r * math.cos(turn + 2 * math.pi * k / n) for k in range(n)],
        [cy + r * math.sin(turn + 2 * math.pi * k / n) for k in range(n)],
    )


def demo_series(n_sections=4):
    """Sections with three structures (one open), two alignments ("default", "manual")."""
    sections = []
    for k in range(n_sections):
        a = 0.05 * k
        default = [math.cos(a), -math.sin(a), 0.1 * k, math.sin(a), math.cos(a), -0.05 * k]
        manual = [1.0 + 0.01 * k, 0.02, 0.3, -0.01, 0.98, 0.2 * k]
        contours = {
            "dendrite": [trace(*_polygon(1.0 + 0.02 * k, 1.5, 0.3, 12, 0.1 * k))],
            "spine": [
                trace(*_polygon(1.6, 1.2 + 0.01 * k, 0.08, 6, 0.0)),
                trace(*_polygon(0.5, 2.0, 0.05, 5, 0.3)),
            ],
            "axon path": [trace([0.1, 0.5, 0.9, 1.3], [0.2, 0.25 + 0.01 * k, 0.3, 0.2], closed=False)],
        }
        sections.append(
            section({"default": default, "manual": manual}, contours, thickness=0.05 + 0.01 * (k % 2))
        )
    series = {"current_section": 0, "src_dir": "", "alignment": "default", "object_groups": {}}
    return {"series": series, "sections": sections}


def file_mapping(data, name):
    """The same series in the older file-name layout (``NAME.ser``, ``NAME.N``)."""
    data = copy.deepcopy(data)
    series = data["series"]
    sections = data["sections"]
    items = sections.items() if isinstance(sections, dict) else enumerate(sections)
    out = {}
    listed = {}
    for number, sec in items:
        if sec is None:
            continue
        out[f"{name}.{number}"] = sec
        listed[str(number)] = f"{name}.{number}"
    series["sections"] = listed
    return {f"{name}.ser": series, **out}


def write(path, data):
    path.write_text(json.dumps(data))
    return path
