"""Run by test_pyreconstruct_client.py under the PyReconstruct virtual environment, not by pytest.

``python pyreconstruct_client.py RESULT.json PATH [PATH ...]`` opens every ``.jser`` PATH with
PyReconstruct's own ``Series.openJser`` and imports every folder PATH (a RECONSTRUCT series) with
its ``xmlToJSON`` (headless: ``QT_QPA_PLATFORM=offscreen``), and writes what PyReconstruct read,
per path: the current alignment, the z values, and per section the thickness, mag, every
alignment's six numbers and the traces (name, closed, points). A path that does not open is
recorded with its traceback. Standard library and PyReconstruct only.
"""

from __future__ import annotations

import json
import sys
import traceback


def _read(path: str) -> dict:
    import os

    if os.path.isdir(path):
        from PyReconstruct.modules.backend.func.xml_json_conversions import xmlToJSON

        series = xmlToJSON(path)
    else:
        from PyReconstruct.modules.datatypes.series import Series

        series = Series.openJser(path)
    if series is None:
        return {"exception": "PyReconstruct returned no series (cancelled)"}
    try:
        out = {"alignment": series.alignment, "z": {str(k): v for k, v in series.getZValues().items()}}
        sections = {}
        for number in sorted(series.sections):
            section = series.loadSection(number)
            contours = {}
            for name, contour in section.contours.items():
                contours[name] = [
                    {"closed": bool(t.closed), "points": [list(p) for p in t.points]}
                    for t in contour.getTraces()
                ]
            sections[str(number)] = {
                "thickness": section.thickness,
                "mag": section.mag,
                "tforms": {name: list(t.getList()) for name, t in section.tforms.items()},
                "contours": contours,
            }
        out["sections"] = sections
        return out
    finally:
        series.close()


def main(argv: list[str]) -> int:
    result_path, *paths = argv
    results = {}
    for path in paths:
        try:
            results[path] = _read(path)
        except Exception:  # recorded for the test to report, with the traceback
            results[path] = {"exception": traceback.format_exc()}
    with open(result_path, "w", encoding="utf-8") as f:
        json.dump(results, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
