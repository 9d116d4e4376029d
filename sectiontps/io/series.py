"""A serial-section stack as read from files: series, sections, traces.

Coordinates
-----------
Every section has two frames:

* the **image frame** (also called *untransformed* or *as acquired*): where
  a trace lies on the section's own image, in the series' length units
  (pixels times the image magnification). Neighbouring sections are
  misaligned in this frame; it is what a registration works on.
* the **section frame** (*aligned*): the common frame of the whole stack,
  after the alignment stored in the file.

:attr:`Trace.points` are always in the image frame. :attr:`Section.transform`
is the stored alignment as a 3x3 homogeneous affine matrix mapping image
frame -> section frame; :meth:`Section.to_section` applies it (exactly, also
when the file stores a nonlinear polynomial) and
:meth:`Section.transformed_traces` returns the traces in the section frame.
This is PyReconstruct's own convention (traces in image coordinates, a
``tform`` per alignment mapping them into the field); RECONSTRUCT files,
which store each trace under its own transform, are brought into it by
:func:`sectiontps.io.read_reconstruct_series`.

Alignments
----------
A PyReconstruct series stores several named alignments (``tforms``);
:attr:`Section.alignments` holds every one of them (name -> image ->
section matrix) and :attr:`Section.transform` is the chosen one
(:attr:`Series.alignment`). :meth:`Series.with_alignment` switches to another
named alignment; :meth:`Series.alignment_names` lists them. A RECONSTRUCT
series stores one alignment (its image transforms), which is
:attr:`Section.transform`; its ``alignments`` are empty.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["PolynomialTransform", "Section", "Series", "SeriesWarning", "Trace"]


#: PyReconstruct's built-in identity alignment (never stored in ``tforms``).
NO_ALIGNMENT = "no-alignment"


class SeriesWarning(UserWarning):
    """Something in a series file was skipped or repaired while reading it."""


def _points(points, what: str) -> np.ndarray:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        msg = f"{what}: points must have shape (m, 2), got {arr.shape}"
        raise ValueError(msg)
    if not np.all(np.isfinite(arr)):
        msg = f"{what}: points contain non-finite values"
        raise ValueError(msg)
    arr = arr.copy()
    arr.flags.writeable = False
    return arr


def _apply(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ matrix[:2, :2].T + matrix[:2, 2]


@dataclass(frozen=True)
class Trace:
    """One traced contour of a section.

    Parameters
    ----------
    name : str
        The structure's name as stored (RECONSTRUCT ``Contour name``,
        PyReconstruct contour key). Several traces may share a name.
    points : (m, 2) array_like of float
        Vertices in order, in the section's **image frame** (see the module
        docstring). A closed trace does not repeat its first vertex.
    closed : bool
        Whether the last vertex joins the first.

    Examples
    --------
    >>> t = Trace("axon", [[0, 0], [1, 0], [0, 1]], True)
    >>> t.points.shape, t.closed
    ((3, 2), True)
    """

    name: str
    points: np.ndarray
    closed: bool = True

    def __post_init__(self):
        object.__setattr__(self, "points", _points(self.points, f"trace {self.name!r}"))
        object.__setattr__(self, "closed", bool(self.closed))


@dataclass(frozen=True)
class PolynomialTransform:
    """RECONSTRUCT's quadratic 2D polynomial (``Transform dim="4".."6"``).

    Parameters
    ----------
    xcoef, ycoef : (6,) array_like of float
        Coefficients ``a`` and ``b`` in RECONSTRUCT's basis
        ``(1, x, y, x y, x^2, y^2)``, exactly as stored in the file.

    Notes
    -----
    The forward map (RECONSTRUCT's ``Nform::X``/``Nform::Y``) is

    .. math:: x' = a_0 + a_1 x + a_2 y + a_3 x y + a_4 x^2 + a_5 y^2,
              \\quad y' = b_0 + b_1 x + \\dots + b_5 y^2 .

    RECONSTRUCT's polynomial maps **section -> stored** coordinates; the
    section coordinates of a stored point are found by inverting it
    (``Nform::XYinverse``, Newton's method), here vectorised and iterated to
    convergence.

    Examples
    --------
    >>> p = PolynomialTransform([0.1, 1, 0, 0.01, 0, 0], [0, 0, 1, 0, 0, 0])
    >>> x = np.array([[0.5, 0.25]])
    >>> bool(np.allclose(p.inverse(p(x)), x))
    True
    """

    xcoef: np.ndarray
    ycoef: np.ndarray

    def __post_init__(self):
        for name in ("xcoef", "ycoef"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (6,) or not np.all(np.isfinite(arr)):
                msg = f"PolynomialTransform {name} must be 6 finite numbers, got {arr!r}"
                raise ValueError(msg)
            arr = arr.copy()
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    def _basis(self, points: np.ndarray) -> np.ndarray:
        x, y = points[:, 0], points[:, 1]
        return np.stack([np.ones_like(x), x, y, x * y, x * x, y * y], axis=1)

    def __call__(self, points) -> np.ndarray:
        """Forward map of ``(m, 2)`` points."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        basis = self._basis(pts)
        return np.stack([basis @ self.xcoef, basis @ self.ycoef], axis=1)

    def jacobian(self, points) -> np.ndarray:
        """The Jacobians of the forward map.

        Parameters
        ----------
        points : (m, 2) array_like
            Where to evaluate them.

        Returns
        -------
        (m, 2, 2) ndarray
            ``out[k, i, j]``: the derivative of output ``i`` by input ``j`` at
            point ``k``.

        Examples
        --------
        >>> shear = PolynomialTransform([0, 1, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0])  # y' = y + x y
        >>> shear.jacobian([[2.0, 3.0]]).tolist()
        [[[1.0, 0.0], [3.0, 3.0]]]
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        x, y = pts[:, 0], pts[:, 1]
        out = np.empty((len(pts), 2, 2))
        for row, c in enumerate((self.xcoef, self.ycoef)):
            out[:, row, 0] = c[1] + c[3] * y + 2.0 * c[4] * x
            out[:, row, 1] = c[2] + c[3] * x + 2.0 * c[5] * y
        return out

    @property
    def affine(self) -> np.ndarray:
        """The 3x3 matrix of the constant and linear terms alone."""
        a, b = self.xcoef, self.ycoef
        return np.array([[a[1], a[2], a[0]], [b[1], b[2], b[0]], [0.0, 0.0, 1.0]])

    @property
    def is_affine(self) -> bool:
        """True when the quadratic terms vanish (to 1e-12 of the linear ones)."""
        scale = max(1.0, float(np.abs(self.affine[:2, :2]).max()))
        quad = max(np.abs(self.xcoef[3:]).max(), np.abs(self.ycoef[3:]).max())
        return bool(quad <= 1e-12 * scale)

    def inverse(self, points, *, tol: float = 1e-12, max_iter: int = 50) -> np.ndarray:
        """Points ``x`` with ``self(x) = points``, by Newton's method.

        Starts from the inverse of the affine part.

        Parameters
        ----------
        points : (m, 2) array_like
            Points in the output frame of the map.
        tol : float, default: 1e-12
            Convergence: the largest residual, relative to the points' largest
            coordinate (at least 1).
        max_iter : int, default: 50
            Newton steps at most.

        Returns
        -------
        (m, 2) ndarray
            The points that the map sends to ``points``.

        Raises
        ------
        ValueError
            A point that does not converge (a fold of the polynomial).

        Examples
        --------
        >>> bend = PolynomialTransform([0, 1, 0, 0, 0.01, 0], [0, 0, 1, 0, 0, 0])  # x' = x + 0.01 x^2
        >>> x = bend.inverse([[11.0, 5.0]])
        >>> x.round(9).tolist(), bend(x).round(9).tolist()
        ([[10.0, 5.0]], [[11.0, 5.0]])
        """
        target = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        x = _apply(np.linalg.inv(self.affine), target)
        scale = max(1.0, float(np.abs(target).max(initial=0.0)))
        for _ in range(max_iter):
            resid = self(x) - target
            if np.abs(resid).max(initial=0.0) <= tol * scale:
                return x
            step = np.linalg.solve(self.jacobian(x), resid[:, :, None])[:, :, 0]
            x = x - step
        bad = np.flatnonzero(np.abs(self(x) - target).max(axis=1) > 1e-9 * scale)
        if bad.size == 0:
            return x
        msg = (
            f"polynomial transform could not be inverted at {bad.size} point(s), "
            f"first {target[bad[0]].tolist()}"
        )
        raise ValueError(msg)


class _ReadOnlyMapping(Mapping):
    """A read-only mapping that pickles (``types.MappingProxyType`` does not)."""

    __slots__ = ("_data",)

    def __init__(self, data):
        frozen = {}
        for key, value in dict(data).items():
            if isinstance(value, np.ndarray) and value.flags.writeable:
                value = value.copy()
                value.flags.writeable = False
            frozen[key] = value
        object.__setattr__(self, "_data", frozen)

    def __setattr__(self, name, value):
        msg = "alignments are read-only"
        raise AttributeError(msg)

    def __getitem__(self, key):
        return self._data[key]

    def __iter__(self) -> Iterator:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __repr__(self) -> str:
        return repr(self._data)

    def __reduce__(self):
        return (_ReadOnlyMapping, (self._data,))


def _matrix(matrix, what: str) -> np.ndarray:
    arr = np.asarray(matrix, dtype=np.float64)
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        msg = f"{what}: transform must be a finite (3, 3) matrix, got shape {arr.shape}"
        raise ValueError(msg)
    if not np.allclose(arr[2], [0.0, 0.0, 1.0]):
        msg = f"{what}: transform's last row must be (0, 0, 1), got {arr[2].tolist()}"
        raise ValueError(msg)
    if abs(np.linalg.det(arr[:2, :2])) < 1e-300:
        msg = f"{what}: transform is singular"
        raise ValueError(msg)
    arr = arr.copy()
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True)
class Section:
    """One section of a series.

    Parameters
    ----------
    index : int
        Section number as stored (RECONSTRUCT file suffix, PyReconstruct
        position).
    z : float
        Position along the cutting axis, in series units, computed as the
        source program does (cumulative thickness, see the readers).
    thickness : float
        Section thickness as stored.
    traces : tuple of Trace
        The traced contours, points in the image frame.
    transform : (3, 3) array_like of float
        Stored alignment, image frame -> section frame, homogeneous:
        ``x_section = transform @ [x, y, 1]``. When :attr:`polynomial` is
        set this is the affine least-squares fit of the exact map over the
        section's extent (documented approximation; use :meth:`to_section`
        for the exact map).
    source : str
        The file the section was read from.
    polynomial : PolynomialTransform or None
        RECONSTRUCT's nonlinear image polynomial (section -> image frame, its
        own direction) when the file stores one; None for affine sections.
    domain : (k, 2) array or None
        Outline of the section's image in the image frame, when stored.
    alignments : mapping of str to (3, 3) array_like, optional
        Every named alignment the file stores for this section
        (PyReconstruct ``tforms``), name -> image -> section matrix; kept as a
        read-only mapping of read-only arrays. ``transform`` is one of them
        (or a matrix given by the caller); empty for RECONSTRUCT sections,
        which store a single alignment.

    Examples
    --------
    >>> s = Section(1, 0.05, 0.05, (Trace("a", [[0, 0], [1, 0], [0, 1]]),),
    ...             [[1, 0, 2], [0, 1, 3], [0, 0, 1]], "demo.1")
    >>> s.transformed_traces()[0].points[0].tolist()
    [2.0, 3.0]
    >>> s = Section(1, 0.05, 0.05, (), np.eye(3), "demo.1",
    ...             alignments={"default": np.eye(3), "moved": [[1, 0, 5], [0, 1, 0], [0, 0, 1]]})
    >>> sorted(s.alignments), float(s.with_alignment("moved").transform[0, 2])
    (['default', 'moved'], 5.0)
    """

    index: int
    z: float
    thickness: float
    traces: tuple[Trace, ...]
    transform: np.ndarray
    source: str
    polynomial: PolynomialTransform | None = None
    domain: np.ndarray | None = field(default=None)
    alignments: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        what = f"section {self.index} ({self.source})"
        object.__setattr__(self, "transform", _matrix(self.transform, what))
        object.__setattr__(self, "traces", tuple(self.traces))
        if not isinstance(self.alignments, Mapping):
            msg = f"{what}: alignments must map alignment names to matrices, got {self.alignments!r}"
            raise ValueError(msg)
        named = {}
        for name, matrix in self.alignments.items():
            if not isinstance(name, str):
                msg = f"{what}: alignment names must be strings, got {name!r}"
                raise ValueError(msg)
            named[name] = _matrix(matrix, f"{what} alignment {name!r}")
        object.__setattr__(self, "alignments", _ReadOnlyMapping(named))
        if self.domain is not None:
            object.__setattr__(self, "domain", _points(self.domain, f"{what} domain"))
        for value, name in ((self.z, "z"), (self.thickness, "thickness")):
            if not np.isfinite(value):
                msg = f"{what}: {name} must be finite, got {value!r}"
                raise ValueError(msg)

    def with_alignment(self, name: str) -> Section:
        """This section with ``transform`` set to its alignment ``name``.

        ``"no-alignment"`` (PyReconstruct's built-in identity, never stored)
        is the identity unless the file stores an alignment of that name.

        Parameters
        ----------
        name : str
            One of :attr:`alignments`, or ``"no-alignment"``.

        Returns
        -------
        Section
            A copy (traces shared); a RECONSTRUCT polynomial is dropped, the
            named alignment being affine.

        Raises
        ------
        ValueError
            ``name`` is not a string, or the section has no such alignment
            (naming the ones it has).

        Examples
        --------
        >>> square = Trace("cell", np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))
        >>> shift = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]])
        >>> section = Section(0, 0.0, 1.0, (square,), shift, "example", alignments={"default": shift})
        >>> section.with_alignment("no-alignment").transformed_traces()[0].points[1].tolist()
        [1.0, 0.0]
        """
        if not isinstance(name, str):
            msg = f"section {self.index} ({self.source}): an alignment name must be a string, got {name!r}"
            raise ValueError(msg)
        if name in self.alignments:
            matrix = self.alignments[name]
        elif name == NO_ALIGNMENT:
            matrix = np.eye(3)
        else:
            msg = (
                f"section {self.index} ({self.source}): no alignment {name!r}; "
                f"this section has {sorted(self.alignments)}"
            )
            raise ValueError(msg)
        if self.polynomial is not None:
            return replace(self, transform=matrix, polynomial=None)
        return replace(self, transform=matrix)

    def to_section(self, points) -> np.ndarray:
        """Map image-frame points into the section (aligned) frame, exactly.

        Parameters
        ----------
        points : (m, 2) array_like
            Points in the frame of the section's image (its traces' frame).

        Returns
        -------
        (m, 2) ndarray
            The same points placed by the stored alignment (a RECONSTRUCT
            polynomial included).

        Examples
        --------
        >>> shift = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]])
        >>> section = Section(0, 0.0, 1.0, (), shift, "example")
        >>> section.to_section([[1.0, 1.0]]).tolist(), section.to_image([[6.0, -1.0]]).tolist()
        ([[6.0, -1.0]], [[1.0, 1.0]])
        """
        pts = _points(points, f"section {self.index}")
        if self.polynomial is not None:
            return self.polynomial.inverse(pts)
        return _apply(self.transform, pts)

    def to_image(self, points) -> np.ndarray:
        """Map section-frame (aligned) points into the image frame, exactly.

        The inverse of :meth:`to_section`.

        Parameters
        ----------
        points : (m, 2) array_like
            Points in the section's aligned frame.

        Returns
        -------
        (m, 2) ndarray
            The same points in the frame of the section's image.

        Examples
        --------
        >>> turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 degrees
        >>> Section(0, 0.0, 1.0, (), turn, "example").to_image([[0.0, 1.0]]).round(12).tolist()
        [[1.0, 0.0]]
        """
        pts = _points(points, f"section {self.index}")
        if self.polynomial is not None:
            return self.polynomial(pts)
        return _apply(np.linalg.inv(self.transform), pts)

    def transformed_traces(self) -> tuple[Trace, ...]:
        """The traces in the section (aligned) frame.

        Returns
        -------
        tuple of Trace
            Each trace with its points mapped by :meth:`to_section`, names and
            ``closed`` kept.

        Examples
        --------
        >>> square = Trace("cell", np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))
        >>> shift = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]])
        >>> section = Section(0, 0.0, 1.0, (square,), shift, "example", alignments={"default": shift})
        >>> [(t.name, t.points[2].tolist()) for t in section.transformed_traces()]
        [('cell', [6.0, -1.0])]
        """
        return tuple(Trace(t.name, self.to_section(t.points), t.closed) for t in self.traces)

    def traces_named(self, name: str) -> tuple[Trace, ...]:
        """The traces called ``name`` (image frame).

        Parameters
        ----------
        name : str
            A trace (contour) name, as stored.

        Returns
        -------
        tuple of Trace
            Those traces, in the order of the file (empty if there is none).

        Examples
        --------
        >>> square = Trace("cell", np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))
        >>> shift = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]])
        >>> section = Section(0, 0.0, 1.0, (square,), shift, "example", alignments={"default": shift})
        >>> len(section.traces_named("cell")), len(section.traces_named("axon"))
        (1, 0)
        """
        return tuple(t for t in self.traces if t.name == name)


@dataclass(frozen=True)
class Series:
    """An ordered stack of sections.

    Parameters
    ----------
    name : str
        Series name (file stem).
    sections : tuple of Section
        Sorted by index.
    source : str
        The series file.
    alignment : str or None, optional
        The name of the alignment that is each section's ``transform``
        (PyReconstruct: the series' current ``alignment`` unless another was
        asked for); None when the transforms are not a named alignment
        (RECONSTRUCT series, or matrices given by the caller).
    units : str or None, optional
        The series' length unit as the file names it (RECONSTRUCT's
        ``<Series units="microns">``); None when it names none.

    Examples
    --------
    >>> Series("empty", (), "empty.ser").trace_names()
    []
    >>> moved = [[1, 0, 5], [0, 1, 0], [0, 0, 1]]
    >>> sec = Section(0, 0.05, 0.05, (), np.eye(3), "d.jser",
    ...               alignments={"default": np.eye(3), "moved": moved})
    >>> series = Series("d", (sec,), "d.jser", alignment="default")
    >>> series.alignment_names(), float(series.with_alignment("moved").sections[0].transform[0, 2])
    (['default', 'moved'], 5.0)
    """

    name: str
    sections: tuple[Section, ...]
    source: str
    alignment: str | None = None
    units: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "sections", tuple(self.sections))
        if self.alignment is not None and not isinstance(self.alignment, str):
            msg = f"series {self.name!r} ({self.source}): alignment must be a name, got {self.alignment!r}"
            raise ValueError(msg)
        if self.units is not None and not isinstance(self.units, str):
            msg = f"series {self.name!r} ({self.source}): units must be a name, got {self.units!r}"
            raise ValueError(msg)

    def alignment_names(self) -> list[str]:
        """The names of the alignments stored in any section.

        Returns
        -------
        list of str
            Sorted; empty for a RECONSTRUCT series, which stores one
            alignment and no names.

        Examples
        --------
        >>> square = Trace("cell", np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))
        >>> shift = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]])
        >>> sections = tuple(Section(k, float(k), 1.0, (square, Trace("axon", square.points + 0.5)), shift,
        ...                          "example", alignments={"default": shift, "manual": np.eye(3)})
        ...                  for k in (1, 2))
        >>> series = Series("example", sections, "example", alignment="default")
        >>> series.alignment_names()
        ['default', 'manual']
        """
        return sorted({name for s in self.sections for name in s.alignments})

    def with_alignment(self, name: str) -> Series:
        """A copy whose sections' ``transform`` is their alignment ``name``.

        Parameters
        ----------
        name : str
            A stored alignment name (see :meth:`alignment_names`), or
            ``"no-alignment"`` (PyReconstruct's identity).

        Returns
        -------
        Series
            New sections (traces shared), ``alignment`` set to ``name``.

        Raises
        ------
        ValueError
            ``name`` is not a string; no section has it (naming the
            alignments there are); some sections lack it (naming them).

        Examples
        --------
        >>> square = Trace("cell", np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))
        >>> shift = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]])
        >>> sections = tuple(Section(k, float(k), 1.0, (square, Trace("axon", square.points + 0.5)), shift,
        ...                          "example", alignments={"default": shift, "manual": np.eye(3)})
        ...                  for k in (1, 2))
        >>> series = Series("example", sections, "example", alignment="default")
        >>> manual = series.with_alignment("manual")
        >>> manual.alignment, manual.sections[0].transformed_traces()[0].points[2].tolist()
        ('manual', [1.0, 1.0])
        """
        where = f"series {self.name!r} ({self.source})"
        if not isinstance(name, str):
            msg = f"{where}: an alignment name must be a string, got {name!r}"
            raise ValueError(msg)
        names = self.alignment_names()
        if name not in names and name != NO_ALIGNMENT:
            there = f"the alignments there are {names}" if names else "it stores no named alignments"
            msg = f"{where}: no section has alignment {name!r}; {there}"
            raise ValueError(msg)
        lacking = [s.index for s in self.sections if name not in s.alignments]
        if lacking and name != NO_ALIGNMENT:
            shown = ", ".join(str(i) for i in lacking[:10]) + (", ..." if len(lacking) > 10 else "")
            msg = f"{where}: alignment {name!r} is missing from {len(lacking)} section(s): {shown}"
            raise ValueError(msg)
        sections = tuple(s.with_alignment(name) for s in self.sections)
        return replace(self, sections=sections, alignment=name)

    def __len__(self) -> int:
        return len(self.sections)

    def __iter__(self):
        return iter(self.sections)

    def section(self, index: int) -> Section:
        """The section with number ``index``.

        Parameters
        ----------
        index : int
            The section's number in the series (not its position).

        Returns
        -------
        Section

        Raises
        ------
        KeyError
            No section has that number (naming it).

        Examples
        --------
        >>> square = Trace("cell", np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))
        >>> shift = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]])
        >>> sections = tuple(Section(k, float(k), 1.0, (square, Trace("axon", square.points + 0.5)), shift,
        ...                          "example", alignments={"default": shift, "manual": np.eye(3)})
        ...                  for k in (1, 2))
        >>> series = Series("example", sections, "example", alignment="default")
        >>> series.section(2).z
        2.0
        """
        for s in self.sections:
            if s.index == index:
                return s
        msg = f"series {self.name!r} has no section {index}"
        raise KeyError(msg)

    def trace_names(self) -> list[str]:
        """The names of all traces in the series.

        Returns
        -------
        list of str
            Sorted, each name once.

        Examples
        --------
        >>> square = Trace("cell", np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))
        >>> shift = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]])
        >>> sections = tuple(Section(k, float(k), 1.0, (square, Trace("axon", square.points + 0.5)), shift,
        ...                          "example", alignments={"default": shift, "manual": np.eye(3)})
        ...                  for k in (1, 2))
        >>> series = Series("example", sections, "example", alignment="default")
        >>> series.trace_names()
        ['axon', 'cell']
        """
        return sorted({t.name for s in self.sections for t in s.traces})
