"""What every offscreen picture of the package shares: VTK's EGL window, the length unit's name.

The pictures themselves are :mod:`sectiontps.filters.pair_picture` (one
registration) and :mod:`sectiontps.filters.stack_pictures` (a stack: the
sections, the surface, the parameters).
"""

from __future__ import annotations

import os
import sys

__all__ = ["length_unit", "prefer_egl"]


def prefer_egl() -> None:
    """Without a display, ask VTK for EGL at once.

    Otherwise VTK tries X first and warns "bad X server connection" before
    falling back; the variable only matters before the first render window.

    Examples
    --------
    >>> prefer_egl()  # before the first pyvista.Plotter(off_screen=True)
    """
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


#: Unit names as a series spells them -> as an axis writes them.
_UNIT_SYMBOLS = {
    "micron": "µm",
    "microns": "µm",
    "micrometer": "µm",
    "micrometers": "µm",
    "micrometre": "µm",
    "micrometres": "µm",
    "um": "µm",
    "nanometer": "nm",
    "nanometers": "nm",
    "nanometre": "nm",
    "nanometres": "nm",
    "millimeter": "mm",
    "millimeters": "mm",
    "millimetre": "mm",
    "millimetres": "mm",
    "pixel": "px",
    "pixels": "px",
}


def length_unit(units: str | None = None) -> str:
    """The length unit as a picture writes it: ``units`` (a series' own, abbreviated), else "units".

    Parameters
    ----------
    units : str, optional
        A length unit as the data name it (RECONSTRUCT's ``units="microns"``);
        None or empty when unknown (a ``.vtp``'s coordinates).

    Returns
    -------
    str
        The symbol for the common names ("µm", "nm", "mm", "px"), `units`
        itself otherwise, "units" when unknown.

    Examples
    --------
    >>> length_unit("microns"), length_unit("cm"), length_unit(None)
    ('µm', 'cm', 'units')
    """
    if units is None or not str(units).strip():
        return "units"
    return _UNIT_SYMBOLS.get(str(units).strip().lower(), str(units).strip())
