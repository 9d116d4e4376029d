"""Register a whole stack of sections: each to its neighbour, composed towards a reference.

Every section is registered to its neighbour on the side of the reference
section (by default the middle one, which halves the drift of the composed
transforms), from landmark pairs found automatically
(:func:`sectiontps.correspondence.match_sections`) or from hand landmarks.
The pairwise registrations are independent, so they can run on any
:class:`concurrent.futures.Executor`. Composing them gives each section's
rigid transform into the reference frame; ``drift="trend"`` then removes the
slow part of those transforms, which is drift and straightening rather than
acquisition misalignment. A known microtome compression (``compression=``) is
undone in the aligned frame, where the knife's direction is the same for
every section: a first pass aligns the stack as cut, every section is
stretched along the cutting direction turned by its own alignment
(:func:`decompress`), and a second pass registers the corrected sections.

The steps, one module each:

- :mod:`sectiontps.sections`: the stack as given, checked and sorted (:func:`as_stack`);
- :mod:`sectiontps.pairwise`: one section onto its neighbour (:func:`register_pair`);
- :mod:`sectiontps.chain`: who registers onto whom, failed pairs routed round, the
  learnt prior on the turn, the composition;
- :mod:`sectiontps.drift`: the trend removed with ``drift="trend"``;
- :mod:`sectiontps.compression`: the microtome's compression undone.

This module holds the options, :func:`register_stack`, the sections that
came in aligned (corrected against where they came in), the flags and the
result (:class:`StackResult`, its table).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from concurrent.futures import Executor
from dataclasses import dataclass, field

import numpy as np

from .chain import (
    JUMP_DEG,
    LEARN_PAIRS,
    _about,
    _align_to_references,
    _compose,
    _reference_outlines,
    _reference_position,
    _register_chain,
    _share,
    _wrapped,
)
from .compression import _decompressed, check_compression, decompress
from .correspondence import (
    check_match_options,
)
from .drift import _default_sigma, _remove_trend
from .flags import Flag
from .options import check_option
from .pairwise import PairResult, register_pair
from .registration import check_pair_options
from .rigid import RigidTransform, _rotation
from .sections import StackSection, StackWarning, _checked_stack, as_stack
from .units import stack_in_unit, stack_result_in_units
from .validation import ArgumentTypeError

__all__ = [
    "ALIGNMENTS",
    "DRIFT_MODES",
    "STACK_METHODS",
    "TABLE_COLUMNS",
    "PairResult",
    "StackResult",
    "StackSection",
    "StackWarning",
    "as_stack",
    "check_compression",
    "decompress",
    "register_pair",
    "register_stack",
]

#: ``"none"``: compose the pairwise transforms as they are. ``"trend"``: keep
#: the stack's large-scale shape and remove only section-to-section jitter.
DRIFT_MODES = ("none", "trend")
#: How each pair is registered from its landmark pairs: the constrained
#: thin-plate spline (``"default"``, ``"paper"``, see :data:`sectiontps.METHODS`)
#: or the least-squares rigid fit (``"procrustes"``).
STACK_METHODS = ("default", "paper", "procrustes")
#: Where a stack's alignment comes from (see :func:`register_stack`).
ALIGNMENTS = ("auto", "stored", "refine")
#: ``alignment="refine"``: the largest turn of a section against its
#: neighbour searched, in degrees (stored alignments are already close).
REFINE_MAX_ROTATION = 10.0
#: ``alignment="refine"`` (and sections that came in aligned): weight of the
#: prior "no change" on each section against one pairwise step. 1 lets the
#: traces move a section that both its neighbours place elsewhere two thirds of
#: the way, and holds a run of pairs biased alike (outlines that change shape
#: from section to section) to about one step's worth instead of their sum: on
#: the aligned mystery-object series, refine turned sections by a median 0.55
#: and at most 5.0 degrees with 1, 1.1 and 11.2 with 0.25.
REFINE_PRIOR_WEIGHT = 1.0
#: ``alignment="refine"``: how closely the traces on both sides of a section
#: must agree on where it is (a turn in degrees, a shift as a share of the
#: sections' RMS radius) for its prior to be released (``REFINE_SLIP``), so
#: that a section stored far from where they put it (a mounting slip) moves
#: there instead of being held two thirds of the way and dragging its
#: neighbours (a section stored 40 degrees off: left 18.8 off, its
#: neighbours turned by up to 9.6, with the prior kept).
REFINE_PRIOR_SCALE_DEG = 2.0
REFINE_PRIOR_SCALE = 0.02
#: ``alignment="refine"``: how far (in those scales: 10 degrees, 10 % of the
#: radius) the traces on both sides must agree to put a section before its
#: prior is released. Shape changes make neighbouring pairs agree on turns of
#: a few degrees that are not there (the aligned mystery-object series: 4-5
#: degrees at sections 35-36, which a release at 2 degrees followed).
REFINE_SLIP = 5.0
#: What is left of the prior of a section the traces agree to be elsewhere
#: (a slip of 40 degrees is then followed to 0.02).
_RELEASED = 1e-3
#: Reweighting steps at most (the release settles in 2-3).
_RELEASE_ITERATIONS = 20
#: ``alignment="auto"``: sections whose median confident pair turns by less
#: than this (degrees), and whose pairs' shifts change from one pair to the
#: next by less than ``ALIGNED_SHIFT`` of the sections' RMS radius (median),
#: came in aligned (by hand, by the microscope): they are
#: corrected against that, as ``"refine"`` does, rather than chained, which
#: would only add up the pairs' errors (on an aligned RECONSTRUCT series the
#: chain turned sections by a median 6.7 degrees, anchored 0).
ALIGNED_TURN_DEG = 5.0
ALIGNED_SHIFT = 0.05


@dataclass(frozen=True)
class StackResult:
    """A registered stack.

    Attributes
    ----------
    sections : tuple of StackSection
        Sorted by z.
    reference : int
        Position (in ``sections``) of the reference section.
    drift : str
        The drift mode used.
    steps : tuple of (PairResult or None)
        Per section, its registration onto its neighbour (None for the
        reference and for sections without contours).
    neighbours : tuple of int
        Per section, the position of the section it was registered to (-1
        for the reference and for sections without contours).
    composed : tuple of RigidTransform
        Per section, the composed transform section frame -> reference frame,
        before drift control.
    transforms : tuple of RigidTransform
        The same after drift control: what aligns the stack.
    compression : (float, float) or None
        The ``(factor, cutting_direction_deg)`` undone (None: none), the
        direction in the reference section's frame (the aligned frame).
        ``sections`` then hold the corrected contours, still in each
        section's acquired frame, and ``steps``, ``composed`` and
        ``transforms`` are those of the corrected sections.
    cutting_directions : tuple of float
        Per section, the cutting direction in its own acquired frame, degrees
        (empty without a compression): the direction its contours were
        stretched along, ``cutting_direction_deg`` minus the section's
        rotation into the reference frame found by the first pass.
    flags : tuple of tuple of str
        Per section: ``reference``, ``empty``, ``failed`` (its pairs or fit
        were refused: carried with its neighbour's transform), ``mirrored``,
        ``ambiguous``, ``unmatched`` (structures without a partner),
        ``self-intersecting``, ``dropped-contour``.
    warnings : tuple of str
        Everything that was worked around, in words.
    drift_shares : tuple of float
        With ``drift="trend"``: how much of the smooth trend of the rotation
        and of the x and y translation was taken out (1 all, 0 none; see
        :func:`register_stack`); empty otherwise.
    frame : {"reference", "input", "references"}
        The aligned frame: the reference section's (its neighbours chained
        onto it), the input's own (``alignment`` stored or refine, or
        sections that came in aligned: each corrected against where it
        was; for a series, the series' aligned frame), or that of the
        ``references``. The table's ``Frame`` column.
    options : dict
        The options the stack was registered with (``method``,
        ``drift_sigma``, ``compression``, ``alignment``, the matching and
        fitting options, ...), for the record.

    See Also
    --------
    register_stack : What builds it.

    Examples
    --------
    Three sections of an elliptic outline, each turned its own way; the
    middle one is the reference and the others are registered onto it:

    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    >>> outline = np.column_stack([50 * np.cos(t) + 8 * np.cos(2 * t), 30 * np.sin(t)])
    >>> def turned(p, deg):
    ...     a = np.radians(deg)
    ...     return p @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
    >>> stack = [(float(z), {"body": turned(outline, a)}) for z, a in enumerate([4.0, -3.0, 0.0])]
    >>> result = register_stack(stack, method="procrustes")
    >>> result.reference, result.neighbours, result.flags, result.failed
    (1, (1, -1, 1), ((), ('reference',), ()), ())
    >>> [round(t.angle_deg, 3) for t in result.transforms]   # into the reference's frame
    [-7.0, 0.0, -3.0]
    """

    sections: tuple[StackSection, ...]
    reference: int
    drift: str
    steps: tuple
    neighbours: tuple[int, ...]
    composed: tuple[RigidTransform, ...]
    transforms: tuple[RigidTransform, ...]
    flags: tuple[tuple[str, ...], ...]
    warnings: tuple[str, ...]
    options: dict = field(default_factory=dict)
    compression: tuple[float, float] | None = None
    cutting_directions: tuple[float, ...] = ()
    drift_shares: tuple[float, ...] = ()
    frame: str = "reference"

    @property
    def failed(self) -> tuple[int, ...]:
        """Positions of the sections whose registration failed."""
        return tuple(i for i, f in enumerate(self.flags) if "failed" in f)

    def decompressed(self, position: int, points) -> np.ndarray:
        """Points ``(m, 2)`` of section ``position`` (acquired frame), compression undone.

        What ``transforms[position]`` expects: the stretch of :func:`decompress`
        by ``1 / factor`` along ``cutting_directions[position]`` about the
        section's contour centroid, as applied to its contours (the points
        unchanged without a compression). ``transforms[position]`` of the
        result is the corrected, aligned geometry.

        Parameters
        ----------
        position : int
            The section's position in :attr:`sections` (sorted by z, not the
            input's order).
        points : (m, 2) array_like
            Points in that section's acquired frame, as cut (a hand
            landmark, an image's pixel centres), in the contours' units.

        Returns
        -------
        (m, 2) ndarray
            The points stretched as the section's contours were (a float
            copy of ``points``, unchanged, without a compression or for a
            section without contours).

        Examples
        --------
        Three sections cut at 80 % along the reference section's x axis; a
        point of the first section, undone and aligned, lies ``1 / 0.8``
        times as far along x as the reference's own point 0 (57.92, -3.04):

        >>> import numpy as np
        >>> t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
        >>> outline = np.column_stack([50 * np.cos(t) + 8 * np.cos(2 * t), 30 * np.sin(t)])
        >>> def turned(p, deg):
        ...     a = np.radians(deg)
        ...     return p @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
        >>> stack = [(float(z), {"body": turned(outline, a)}) for z, a in enumerate([4.0, -3.0, 0.0])]
        >>> result = register_stack(stack, method="procrustes", compression=(0.8, 0.0))
        >>> result.cutting_directions   # the reference's x axis, in each section's own frame
        (7.0, 0.0, 3.0)
        >>> point = stack[0][1]["body"][:1]
        >>> result.transforms[0](result.decompressed(0, point)).round(2)
        array([[72.4 , -3.04]])
        """
        points = np.asarray(points, dtype=float)
        section = self.sections[position]
        if self.compression is None or not section.structures:
            return points
        # stretching about the centroid keeps it, so the corrected contours give it back
        centre = np.vstack([p for _, p in section.structures]).mean(axis=0)
        direction = self.cutting_directions[position]
        return decompress(points, self.compression[0], direction, center=centre)

    def aligned(self, position: int) -> list[tuple[str | None, np.ndarray]]:
        """The contours of section ``position`` in the reference frame, ``(m, 3)`` with z.

        Parameters
        ----------
        position : int
            The section's position in :attr:`sections` (sorted by z, not the
            input's order).

        Returns
        -------
        list of (str or None, (m, 3) ndarray)
            Per structure of the section, its name (None when unnamed) and
            its contour moved by ``transforms[position]``, with the
            section's z as third column (the corrected contours with a
            compression); empty for a section without contours.

        Examples
        --------
        >>> import numpy as np
        >>> t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
        >>> outline = np.column_stack([50 * np.cos(t) + 8 * np.cos(2 * t), 30 * np.sin(t)])
        >>> def turned(p, deg):
        ...     a = np.radians(deg)
        ...     return p @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
        >>> stack = [(float(z), {"body": turned(outline, a)}) for z, a in enumerate([4.0, -3.0, 0.0])]
        >>> result = register_stack(stack, method="procrustes")
        >>> [(name, points.shape) for name, points in result.aligned(2)]
        [('body', (60, 3))]
        >>> name, points = result.aligned(2)[0]   # turned back onto the reference section
        >>> bool(np.allclose(points[:, :2], turned(outline, -3.0))), float(points[0, 2])
        (True, 2.0)
        """
        section = self.sections[position]
        out = []
        for name, pts in section.structures:
            moved = self.transforms[position](pts)
            out.append((name, np.column_stack([moved, np.full(len(moved), section.z)])))
        return out

    def table(self) -> dict[str, np.ndarray]:
        """The per-section table: one entry per column, one row per section (sorted by z).

        Every column is described, with its unit, in :data:`TABLE_COLUMNS`.
        Rotations and translations follow one convention, that of
        :func:`sectiontps.register`: the map from the fixed frame to the
        moving section as acquired. ``RotationDeg``, ``TranslationX``,
        ``TranslationY``: the section's misalignment, aligned frame ->
        section, at the section's aligned centroid ``CentroidX``,
        ``CentroidY`` (the inverse of :attr:`transforms`, which align it). ``StepRotationDeg``,
        ``StepTranslationX``, ``StepTranslationY``, ``Scale``,
        ``BendingEnergy``, ``Anisotropy``: the pairwise registration, fixed =
        neighbour, moving = this section (the rigid step composed, about the
        neighbour's matched centroid). Then ``Landmarks``,
        ``CorrespondenceResidual``, ``Ambiguity``, ``Compression`` and
        ``CuttingDirectionDeg`` (the correction undone, the direction in the
        reference frame), ``SectionCuttingDirectionDeg`` (the direction in
        the section's acquired frame, :attr:`cutting_directions`; factor 1
        and directions 0 without a correction), ``Failed``, ``Flags``
        (:class:`sectiontps.flags.Flag` values, comma-separated), ``Frame``
        (:attr:`frame`).
        Values are never NaN: a section without a registration has step
        rotation 0, scale 1, energy and anisotropy 0 and says so in ``Flags``.

        Returns
        -------
        dict of str to ndarray
            The columns of :data:`TABLE_COLUMNS`, in that order, each an
            array of one value per section (sorted by z): numbers, booleans
            (``Failed``) or strings (``Name``, ``Flags``, ``Frame``).

        Examples
        --------
        >>> import numpy as np
        >>> t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
        >>> outline = np.column_stack([50 * np.cos(t) + 8 * np.cos(2 * t), 30 * np.sin(t)])
        >>> def turned(p, deg):
        ...     a = np.radians(deg)
        ...     return p @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
        >>> stack = [(float(z), {"body": turned(outline, a)}) for z, a in enumerate([4.0, -3.0, 0.0])]
        >>> table = register_stack(stack, method="procrustes").table()
        >>> list(table) == list(TABLE_COLUMNS)
        True
        >>> table["RotationDeg"].round(3) + 0.0, table["Landmarks"], table["Flags"]
        (array([7., 0., 3.]), array([128,   0, 128]), array(['', 'reference', ''], dtype='<U9'))
        """
        rows = [self._row(i) for i in range(len(self.sections))]
        return {key: np.array([r[key] for r in rows]) for key in rows[0]}

    def _row(self, i: int) -> dict:
        section = self.sections[i]
        final = self.transforms[i]
        centre = section.centre
        # reported as every output reports it: aligned frame -> section as acquired
        # (fixed -> moving, as register() does), the inverse of what aligns it
        aligned_centre = final(centre[None])[0]
        misaligned = centre - aligned_centre
        step = self.steps[i]
        reg = step.registration if step is not None else None
        corr = step.correspondence if step is not None else None
        nb = self.neighbours[i]
        factor, direction = self.compression or (1.0, 0.0)
        own = self.cutting_directions[i] if self.compression is not None else 0.0
        return {
            "Section": section.index,
            "Name": section.name,
            "Z": section.z,
            "Neighbour": self.sections[nb].index if nb >= 0 else -1,
            "RotationDeg": -final.angle_deg,
            "TranslationX": misaligned[0],
            "TranslationY": misaligned[1],
            "CentroidX": aligned_centre[0],
            "CentroidY": aligned_centre[1],
            "StepRotationDeg": step.transform.angle_deg if step is not None else 0.0,
            "StepTranslationX": step.transform.translation[0] if step is not None else 0.0,
            "StepTranslationY": step.transform.translation[1] if step is not None else 0.0,
            "Scale": reg.scale if reg is not None else 1.0,
            "BendingEnergy": float(reg.bending_energy or 0.0) if reg is not None else 0.0,
            "Anisotropy": float(reg.anisotropy or 0.0) if reg is not None else 0.0,
            "Landmarks": len(corr.fixed) if corr is not None else 0,
            "CorrespondenceResidual": corr.residual if corr is not None else 0.0,
            "Ambiguity": corr.ambiguity if corr is not None else 0.0,
            "Compression": factor,
            "CuttingDirectionDeg": direction,
            "SectionCuttingDirectionDeg": own,
            "Failed": "failed" in self.flags[i],
            "Flags": ",".join(self.flags[i]),
            "Frame": self.frame,
        }


#: Every column of :meth:`StackResult.table`: (unit, meaning). ``sections.csv``
#: gets them as a sidecar, ``docs/outputs.md`` lists them.
TABLE_COLUMNS = {
    "Section": ("", "the section's position in the input (before sorting by z)"),
    "Name": ("", "the section's label"),
    "Z": ("length", "position along the cutting axis"),
    "Neighbour": ("", "input position of the section it was registered onto (-1: none); up to "
                      "MAX_SKIP sections away where the ones between were not passed on (their "
                      "turn undetermined, their registration failed)"),
    "RotationDeg": ("degrees", "misalignment: turn of the map aligned frame -> section as acquired, "
                    "counter-clockwise (the inverse of what aligns it)"),
    "TranslationX": ("length", "misalignment: shift of the section's aligned centroid by that map, x"),
    "TranslationY": ("length", "misalignment: shift of the section's aligned centroid by that map, y"),
    "CentroidX": ("length", "the section's centroid in the aligned frame, x: where that map is taken"),
    "CentroidY": ("length", "the section's centroid in the aligned frame, y"),
    "StepRotationDeg": ("degrees", "turn of the rigid step composed: neighbour -> this section"),
    "StepTranslationX": ("length", "shift of that step at the neighbour's matched centroid, x"),
    "StepTranslationY": ("length", "shift of that step at the neighbour's matched centroid, y"),
    "Scale": ("", "isotropic scale of the pairwise fit (1: none; outside [0.5, 2] flagged scale)"),
    "BendingEnergy": ("", "bending energy of the pairwise spline (dimensionless, normalised coordinates)"),
    "Anisotropy": ("", "non-similarity part of the plain spline's linear part (0: isotropic)"),
    "Landmarks": ("", "landmark pairs the pairwise fit used"),
    "CorrespondenceResidual": ("", "trimmed RMS misfit of the matched outlines over their RMS radius"),
    "Ambiguity": ("", "score of the best answer over that of the best one turned > 10 degrees away "
                  "(near 1: the outline does not tell its turn)"),
    "Compression": ("", "microtome compression factor undone (1: none)"),
    "CuttingDirectionDeg": ("degrees", "cutting direction of that correction, in the aligned frame"),
    "SectionCuttingDirectionDeg": ("degrees", "the same direction in the section's acquired frame"),
    "Failed": ("", "1: its registration is not trusted (carried or kept as a best guess)"),
    "Flags": ("", "comma-separated reasons (sectiontps.flags.Flag): " + ", ".join(f.value for f in Flag)),
    "Frame": ("", "the aligned frame: reference (the reference section's), input (the sections' own, "
              "or the series' aligned frame) or references (the block faces')"),
}


def _check_choice(name: str, value, choices) -> str:
    if value not in choices:
        msg = f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}"
        raise ValueError(msg)
    return value


def register_stack(
    sections,
    *,
    reference="middle",
    drift: str = "none",
    drift_sigma: float | None = None,
    method: str = "default",
    executor: Executor | None = None,
    progress: Callable[[float], object] | None = None,
    match_options: Mapping | None = None,
    compression=None,
    references=None,
    alignment: str = "auto",
    input_aligned: bool | None = None,
    samples: int | None = None,
    max_rotation: float | None = None,
    **register_options,
) -> StackResult:
    """Register every section of a stack to its neighbour and compose towards a reference.

    Parameters
    ----------
    sections : sequence
        The stack, in any order: ``(z, structures)`` pairs (``structures`` a
        mapping of names to ``(m, 2)`` contours, a sequence of contours or of
        ``(name, contour)`` / ``(name, contour, landmark_ids)`` entries, or
        one ``(m, 2)`` array), :class:`StackSection` or
        :class:`sectiontps.io.series.Section` objects (their closed traces,
        in the image frame: the alignment stored in the series is not used,
        this is what replaces it).
    reference : "middle" or int, default: "middle"
        The section whose frame the stack is aligned to: the middle section
        with contours (halves the drift), or an input index.
    drift : {"none", "trend"}, default: "none"
        ``"none"`` composes the pairwise transforms as they are: errors add
        up as a random walk, and a curved object is straightened (every
        section is aligned to its neighbour). ``"trend"`` keeps the stack's
        large-scale shape: the composed transforms' rotation and translation
        are smoothed along z (Gaussian of width ``drift_sigma``) and only the
        departure from that smooth trend (the section-to-section jitter) is
        corrected; each parameter's trend is taken out in proportion to how
        far it stands above what the jitter alone would make (see Notes).
    drift_sigma : float, optional
        Width of the drift filter in z units; default 5 section spacings.
        Only ``drift="trend"`` uses it (given with another drift: a
        ``StackWarning`` says so).
    method : {"default", "paper", "procrustes"}, default: "default"
        ``"default"`` and ``"paper"`` fit the similarity-constrained
        thin-plate spline (:func:`sectiontps.register` with that method);
        ``"procrustes"`` the least-squares rigid fit.
    executor : concurrent.futures.Executor, optional
        Runs the pairwise registrations (a process pool, a
        ``dask.distributed`` client's executor); default: in this process.
    progress : callable, optional
        Called with the fraction of pairs done.
    match_options : mapping, optional
        Keyword arguments of :func:`sectiontps.correspondence.match_sections`
        (``samples`` and ``max_rotation`` are its ``count`` and
        ``max_rotation``, under the names every layer uses).
    compression : (float, float), optional
        ``(factor, cutting_direction_deg)``: the microtome compression
        measured by the user (section height / block face height, in
        (0, 1]; 1 is none) along the cutting direction, in degrees from the
        x axis of the *reference* section's frame, which is the aligned
        output frame (sections are cut, then mounted each turned its own
        way, so only there is the knife's direction the same for all). The
        stack is registered twice: as cut, then with every section's
        contours (hand landmarks with them) stretched by ``1 / factor``
        along that direction once the first pass has brought it into the
        reference frame (see Notes). Without it the stack keeps the
        compression: areas and lofted volumes come out ``factor`` times too
        small.
    references : sequence, optional
        Outlines of the same sections in one frame that did not move from
        section to section, in any form ``sections`` takes: block-face
        photographs (the block's cut face traced before each section is
        cut), or the sections traced before they were mounted. A section
        with a reference at its z (to a thousandth of the section spacing)
        is registered onto it instead of onto its neighbour, and
        ``transforms`` map into the references' frame. A section without
        one, or whose reference could not place it (flagged
        ``reference-failed``), is registered onto its neighbour towards the
        nearest placed section and composed from there, so drift can only
        build up between placed sections and a curved object keeps its
        shape (``drift`` must be ``"none"``; ``reference`` only says which
        section the table marks, or is the one placed section when the
        references placed none). At least one section with contours needs
        a reference at its z. Onto a reference the matching's ``model``
        defaults to ``"affine"``: a section is compressed against its block
        face, and a similarity would let its matched points slide along the
        outline. The rotation is that of the polar decomposition; the
        translation is exact at the reference's contour centroid (a
        compression about another point is the same as one about there plus
        a shift, which is then counted as mounting).
    alignment : {"auto", "stored", "refine"}, default: "auto"
        Where the alignment comes from. ``"auto"``: registered from the
        traces as given (a series section's image frame). ``"stored"``: the
        sections are taken as already aligned (a series section's traces in
        the series' aligned frame, its stored alignment applied exactly;
        other inputs as given): nothing is registered, every transform is
        the identity, every section is flagged ``stored``. ``"refine"``: the
        same frame, then corrected only where the traces determine it: each
        section is matched onto its neighbour with turns limited to
        ``REFINE_MAX_ROTATION`` degrees (unless ``match_options`` give
        ``max_rotation``), and the corrections are the least-squares
        solution of the pairwise steps with a prior of no change
        (``REFINE_PRIOR_WEIGHT``), so errors of the pairs do not add up
        along the stack and a section the traces do not place stays as
        stored (``drift`` must be ``"none"``; no ``compression`` or
        ``references``). ``transforms`` then map the aligned frame to the
        corrected one: they are each section's change from the stored
        alignment.
    input_aligned : bool, optional
        With ``alignment="auto"``: whether the sections came in aligned, so
        that they are corrected against where they are (as ``"refine"``
        does) instead of chained. None (default): decided from the pairs
        (:data:`ALIGNED_TURN_DEG`, :data:`ALIGNED_SHIFT`), with a warning
        when they did; True or False says so.
    samples : int, optional
        Matching: samples on the longest structure of a section, in
        [8, 4096]; default 128 (``match_options`` ``count``).
    max_rotation : float, optional
        Matching: the largest turn, in degrees in (0, 180], of a section
        against its neighbour that the mounting allows; default any turn
        (``REFINE_MAX_ROTATION`` with ``alignment="refine"``).
    **register_options
        Passed to every pair's :func:`sectiontps.register` (``linear``,
        ``smoothing``, ``anchor``, ``rigid``, ``drop_suspects``) or, with
        ``method="procrustes"``, :func:`sectiontps.register_procrustes`
        (``scaling``, ``robust``): checked here, before any work
        (:func:`sectiontps.registration.check_pair_options`), so an option of
        the other kind of fit or ``center`` (the stack sets each pair's) is
        refused by name.

    Returns
    -------
    StackResult

    Notes
    -----
    With ``T_k`` the rigid part of the registration of section ``k`` onto
    its neighbour ``n(k)`` (fixed -> moving, so ``T_k`` maps the neighbour's
    frame to section ``k``'s), the transform of section ``k`` into the
    reference frame is

    .. math:: A_k = A_{n(k)} \\circ T_k^{-1}, \\qquad A_{ref} = I .

    A section whose pairs are flagged as failed keeps its best-guess
    registration, is flagged, and is not composed into the sections beyond
    it: those are registered again past it (at most ``MAX_SKIP`` sections),
    and it is tried once onto the section on its other side when that one
    no longer depends on it (the first try stands if that fails too);
    a section without any usable fit gets ``T_k = I`` (carried with its
    neighbour). Drift control (``"trend"``) writes
    ``A_k(x) = R(\\phi_k)(x - c) + c + d_k`` about the stack's centre ``c``,
    smooths ``\\phi`` (unwrapped) and ``d`` along z by local quadratic
    regression with Gaussian weights ``w_{kj} = \\exp(-(z_k - z_j)^2 /
    2\\sigma^2)`` over the sections whose registration did not fail, and keeps
    ``\\phi_k - a (\\bar\\phi_k - \\bar\\phi_{ref})`` (likewise each
    component of ``d``): the reference section stays where it is, the slow
    part of the composed transforms (drift, and the straightening of a curved
    object) is not applied. Independent mounting errors have a slow part of
    their own, which the smooth curve picks up by chance; the share ``a`` in
    [0, 1] is the positive-part James-Stein factor that weighs the curve
    against the size such a chance curve has, given the jitter left around
    it (``_trend_shares``), so a trend that the jitter alone explains is not
    taken out (on the demo: rotation 0.19, translation 0.91 and 0.66).

    With ``references``, a section placed by its reference outline
    :math:`B_k` (fixed = :math:`B_k`) has :math:`A_k = T_k^{-1}`: its error is
    its own, none is passed on; the others compose as above from the
    nearest placed section. Aligning neighbours cannot tell a slow drift of
    the mountings from a slow bend of the object (the same sections come
    from either); a frame that did not move can.

    With a compression :math:`(s, \\alpha)`, a first pass of all this on the
    sections as cut gives :math:`A^{(1)}_k`, of rotation :math:`\\phi_k`. In
    the reference frame section ``k``'s correction is the stretch of
    :func:`decompress` along :math:`\\alpha` about the image
    :math:`A^{(1)}_k(m_k)` of its contour centroid :math:`m_k`; pulled back
    through :math:`A^{(1)}_k` it is the stretch of the acquired contours about
    :math:`m_k` along :math:`\\alpha_k = \\alpha - \\phi_k`
    (:attr:`StackResult.cutting_directions`), which gives the result's
    ``sections``. The second pass registers those: matching and fit are
    rigidly equivariant, so this is the same as registering the corrected
    sections in the reference frame, :math:`A^{(1)}_k(\\text{sections}_k)`,
    and composing their (small) transforms with :math:`A^{(1)}_k` (with
    ``drift="trend"`` the trend is taken out of the whole second chain). So
    ``transforms[k]`` maps the corrected contours of section ``k`` in its
    acquired frame to the reference frame: its rotation is still the
    section's whole turn, and ``transforms[k](decompressed(k, p))`` is the
    corrected, aligned point of an acquired point ``p``. The stretch lies
    along :math:`\\alpha` in the first pass's frame, so along
    :math:`\\alpha` plus the second pass's small change of rotation in the
    output. A section whose first pass failed is stretched along a
    direction off by its misalignment.

    Examples
    --------
    Five sections of a tilted elliptic cylinder, each turned a few degrees:

    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    >>> outline = np.column_stack([50 * np.cos(t) + 8 * np.cos(2 * t), 30 * np.sin(t)])
    >>> def turned(p, deg):
    ...     a = np.radians(deg)
    ...     return p @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
    >>> angles = [4.0, -3.0, 0.0, 2.5, -1.5]
    >>> stack = [(float(z), {"body": turned(outline, a)}) for z, a in enumerate(angles)]
    >>> result = register_stack(stack, method="procrustes")
    >>> [round(t.angle_deg, 3) for t in result.transforms]
    [-4.0, 3.0, 0.0, -2.5, 1.5]
    """
    drift, method, alignment, reference, compression, drift_sigma, match_options, register_options = (
        _checked_options(
            drift=drift, method=method, alignment=alignment, reference=reference, compression=compression,
            drift_sigma=drift_sigma, match_options=match_options, samples=samples,
            max_rotation=max_rotation, references=references, executor=executor,
            register_options=register_options,
        )
    )
    scaled, unit = (None, 1.0) if alignment != "auto" or references is not None else stack_in_unit(sections)
    if scaled is not None:  # units far from ordinary (1e-300, 1e300): registered at size 1, then put back
        result = register_stack(
            scaled, reference=reference, drift=drift, drift_sigma=drift_sigma, method=method,
            executor=executor, progress=progress, match_options=match_options, compression=compression,
            input_aligned=input_aligned,
            **register_options)
        return stack_result_in_units(result, unit)
    ordered, notes, earned = _checked_stack(sections, stored=alignment != "auto")
    targets = None
    if references is not None:
        targets, reference_notes = _reference_outlines(ordered, references)
        notes += reference_notes
    for note in notes:
        warnings.warn(note, StackWarning, stacklevel=2)
    ref = _reference_position(reference, ordered)
    if input_aligned is not None and not isinstance(input_aligned, bool):
        msg = f"input_aligned must be True, False or None (decided from the pairs), got {input_aligned!r}"
        raise ValueError(msg)
    kwargs = {
        "method": method,
        "match_options": match_options,
        "register_options": register_options,
    }
    sigma = drift_sigma if drift_sigma is not None else _default_sigma(ordered)
    if alignment == "stored":
        return _stored_result(ordered, ref, notes, earned, kwargs)
    if alignment == "refine":
        if match_options.get("max_rotation") is None:
            match_options["max_rotation"] = REFINE_MAX_ROTATION
        drift = "anchored"
    directions: tuple[float, ...] = ()
    if compression is not None:
        # the first pass only says how each section is turned into the
        # reference frame, where the knife ran the same way for all of them
        first = _align(
            ordered, targets, ref, drift, sigma, notes, kwargs, executor, _share(progress, 0.0, 0.5),
            input_aligned,
        ).transforms
        directions = tuple(_wrapped(compression[1] - t.angle_deg) for t in first)
        ordered = [
            _decompressed(s, compression[0], d) for s, d in zip(ordered, directions, strict=True)
        ]
        progress = _share(progress, 0.5, 1.0)
    found = _align(ordered, targets, ref, drift, sigma, notes, kwargs, executor, progress, input_aligned)
    neighbours, steps, transforms, anchored = found.neighbours, found.steps, found.transforms, found.anchored
    extra = _reported(ordered, neighbours, steps, transforms, found.unplaced, anchored, notes)
    flags = _flags(ordered, steps, ref, earned, extra)
    if drift == "anchored":
        drift = "none"
    return StackResult(
        sections=tuple(ordered),
        reference=ref,
        drift=drift,
        steps=tuple(steps),
        neighbours=tuple(neighbours),
        composed=tuple(found.composed),
        transforms=tuple(transforms),
        flags=tuple(flags),
        warnings=tuple(notes),
        options={
            "method": method,
            "drift_sigma": drift_sigma,
            "compression": compression,
            "references": targets is not None,
            "alignment": alignment,
            "anchored": anchored,
            **kwargs,
        },
        compression=compression,
        cutting_directions=directions,
        drift_shares=found.shares,
        frame="references" if targets is not None else ("input" if anchored else "reference"),
    )


def _checked_options(*, drift, method, alignment, reference, compression, drift_sigma, match_options, samples,
                     max_rotation, references, executor, register_options):
    """:func:`register_stack`'s options, each checked by the options model (:mod:`sectiontps.options`),
    and their combinations, before any work.

    Returns ``(drift, method, alignment, reference, compression, drift_sigma,
    match_options, register_options)``, ``samples`` and ``max_rotation``
    folded into ``match_options``.
    """
    drift = check_option("drift", drift)
    method = check_option("method", method, choices=STACK_METHODS)
    alignment = check_option("alignment", alignment)
    reference = check_option("reference", reference)
    compression = check_option("compression", compression)
    register_options = check_pair_options(method, register_options, STACK_METHODS)
    if alignment != "auto":
        given = [
            name
            for name, value in (("compression", compression), ("references", references))
            if value is not None
        ]
        if drift != "none":
            given.append(f"drift={drift!r}")
        if given:
            msg = (
                f"alignment={alignment!r} keeps the stored alignment's shape of the stack: it "
                f"takes no {' and no '.join(given)} (use alignment='auto')"
            )
            raise ValueError(msg)
    if executor is not None and not isinstance(executor, Executor):
        msg = f"executor must be a concurrent.futures.Executor, got {type(executor).__name__}"
        raise ArgumentTypeError(msg)
    drift_sigma = check_option("drift_sigma", drift_sigma)
    if drift_sigma is not None and drift != "trend":
        warnings.warn(f"drift_sigma={drift_sigma:g} has no effect with drift={drift!r} (it is the width "
                      f"of the filter of drift='trend')", StackWarning, stacklevel=3)
    match_options = dict(check_match_options(match_options) or {})
    for name, key, value in (("samples", "count", samples), ("max_rotation", "max_rotation", max_rotation)):
        if value is None:
            continue
        if match_options.get(key) is not None:
            msg = f"{name} and match_options[{key!r}] say the same thing: give one of them"
            raise ValueError(msg)
        match_options[key] = check_option(name, value)
    if references is not None and drift != "none":
        msg = (
            f"drift={drift!r} needs drift='none' with references: they fix the stack's "
            f"large-scale shape, so there is no drift to control"
        )
        raise ValueError(msg)
    return drift, method, alignment, reference, compression, drift_sigma, match_options, register_options


def _reported(ordered, neighbours, steps, transforms, unplaced, anchored, notes) -> dict[int, set]:
    """Warn of the sections that jump from their neighbours' trend, that could not be placed on
    their references, whose pairs failed or left their turn or shift open (each note also
    appended to ``notes``); return the flags that this adds, by section."""
    extra = {i: {Flag.REFERENCE_FAILED} for i in unplaced}
    for i, trend in _jumps(ordered, steps, transforms, anchored):
        extra.setdefault(i, set()).add(Flag.JUMP)
        message = (
            f"{ordered[i].name}: it is turned by {transforms[i].angle_deg:.1f} degrees, its "
            f"neighbours by {trend:.1f} (median of two a side): more than {JUMP_DEG:g} apart, flagged"
        )
        notes.append(message)
        warnings.warn(message, StackWarning, stacklevel=3)
    for i, error in unplaced.items():
        instead = (
            f"registered onto its neighbour {ordered[neighbours[i]].name} instead"
            if neighbours[i] >= 0
            else "no section could be placed on its reference: the stack is aligned to this one"
        )
        message = f"{ordered[i].name}: registration onto its reference outline failed ({error}); {instead}"
        notes.append(message)
        warnings.warn(message, StackWarning, stacklevel=3)
    for i, step in enumerate(steps):
        if step is not None and not step.ok and neighbours[i] >= 0:
            fate = (
                "kept as a best guess"
                if step.registration is not None
                else "carried with its neighbour's transform"
            )
            message = (
                f"{ordered[i].name}: registration onto {ordered[neighbours[i]].name} failed "
                f"({step.error}); {fate}, not composed further"
            )
            notes.append(message)
            warnings.warn(message, StackWarning, stacklevel=3)
        elif step is not None and not step.composable and neighbours[i] >= 0:
            kept = [what for flag, what in ((Flag.ROTATION_UNDETERMINED, "turn"),
                                            (Flag.TRANSLATION_UNDETERMINED, "shift"))
                    if flag in step.flags]
            message = (
                f"{ordered[i].name}: the outlines do not fix its {' and '.join(kept)} against "
                f"{ordered[neighbours[i]].name}: kept as there (no relative {' or '.join(kept)}), "
                f"flagged {', '.join(f.value for f in step.flags if f.value.endswith('undetermined'))}, "
                f"not composed further"
            )
            notes.append(message)
            warnings.warn(message, StackWarning, stacklevel=3)
    return extra


@dataclass(frozen=True)
class _Alignment:
    """One registration of the stack (:func:`_align`)."""

    neighbours: list[int]  # per section, the one it was registered onto (-1: a root, or none)
    steps: list  # per section, its PairResult (None: a root, or no contours)
    composed: list[RigidTransform]  # per section, composed towards the roots
    transforms: list[RigidTransform]  # the alignment: composed, less the trend with drift="trend"
    shares: tuple = ()  # with drift="trend": the trend's share removed (sectiontps.drift)
    unplaced: dict = field(default_factory=dict)  # onto their reference failed: why, by section
    anchored: bool = False  # corrected against where they came in, not chained


def _align(ordered, targets, ref, drift, sigma, notes, kwargs, executor, progress,
           input_aligned=None) -> _Alignment:
    """One registration of the stack: chained (with the trend removed), anchored, or onto references.

    The sections are corrected against where they came in (``anchored``)
    with ``drift="anchored"`` (alignment refine), or when they came in
    aligned; ``unplaced`` are the sections whose registration onto their
    reference outline failed (they are registered onto a neighbour instead).
    """
    if targets is not None:
        neighbours, steps, composed, _, _, unplaced = _align_to_references(
            ordered, targets, ref, kwargs, executor, progress
        )
        return _Alignment(neighbours, steps, composed, composed, unplaced=unplaced)
    roots = {ref: RigidTransform()}
    neighbours, steps = _register_chain(ordered, roots, kwargs, executor, progress)
    came = _came_aligned(ordered, neighbours, steps) if input_aligned is None else input_aligned
    if drift != "anchored" and came and input_aligned is None:
        notes.append(
            f"the sections came in aligned (half of the confident pairs turn by less than "
            f"{ALIGNED_TURN_DEG:g} degrees, and their shifts change from pair to pair by less than "
            f"{100 * ALIGNED_SHIFT:g} % of the sections' size): corrected against that, as with "
            f"alignment='refine', instead of chained"
        )
        warnings.warn(notes[-1], StackWarning, stacklevel=3)
    if came:
        drift = "anchored"
    if drift == "anchored":
        anchored = _anchored(ordered, neighbours, steps, ref)
        return _Alignment(neighbours, steps, anchored, anchored, anchored=True)
    composed = _compose(ordered, neighbours, steps, roots)
    if drift != "trend":
        return _Alignment(neighbours, steps, composed, composed)
    trusted = np.array(
        [bool(s.structures) and (step is None or step.ok) for s, step in zip(ordered, steps, strict=True)],
        dtype=float,
    )
    transforms, shares = _remove_trend(ordered, composed, ref, sigma, trusted)
    return _Alignment(neighbours, steps, composed, transforms, shares=shares)


def _stored_result(ordered, ref, notes, earned, kwargs) -> StackResult:
    """The stack as stored: every transform the identity, nothing registered."""
    n = len(ordered)
    identity = tuple(_about(RigidTransform(), s.centre) for s in ordered)
    extra = {i: {Flag.STORED} for i in range(n)}
    return StackResult(
        sections=tuple(ordered),
        reference=ref,
        drift="none",
        steps=(None,) * n,
        neighbours=(-1,) * n,
        composed=identity,
        transforms=identity,
        flags=tuple(_flags(ordered, [None] * n, ref, earned, extra)),
        warnings=tuple(notes),
        options={"alignment": "stored", **kwargs},
        frame="input",
    )


def _anchored(ordered, neighbours, steps, ref) -> list[RigidTransform]:
    """Corrections that fit the pairwise steps and a prior of no change, by robust least squares.

    With ``A_k = (phi_k, d_k)`` section ``k``'s correction about the stack's
    centre ``c`` (``x -> R(phi_k)(x - c) + c + d_k``), a step ``T_k`` onto
    neighbour ``n(k)`` says ``A_n(k)^-1 o A_k = T_k^-1``: ``phi_k - phi_n(k)
    = phi`` and ``d_k - d_n(k) = R(phi_n(k)) e`` for ``(phi, e)`` of
    ``T_k^-1`` about ``c``, exactly. The turns are solved first, then the
    shifts with those turns (both linear then). Each equation of a trusted
    step has weight 1 (a turn where the traces do not determine it, none),
    and a prior ``REFINE_PRIOR_WEIGHT * |p_k|^2`` pulls every section towards
    its stored place: a small disagreement of the traces is shared with the
    stored alignment; a section the traces on both sides agree to be
    ``REFINE_SLIP`` scales or more elsewhere (a mounting slip) is moved there,
    and its neighbours are not dragged with it (:func:`_released_chain`).
    """
    filled = [s for s in ordered if s.structures]
    centre = np.mean([s.centre for s in filled], axis=0) if filled else np.zeros(2)
    size = _size(filled, centre)
    n = len(ordered)
    turns, shifts = [], []  # (k, neighbour, measured)
    for k, step in enumerate(steps):
        nb = neighbours[k]
        if step is None or nb < 0 or not step.ok:
            continue
        relative = RigidTransform.from_matrix(step.transform.inverse().matrix, center=centre)
        if Flag.ROTATION_UNDETERMINED not in step.flags:
            turns.append((k, nb, np.array([relative.angle_deg])))
        if Flag.TRANSLATION_UNDETERMINED not in step.flags:
            shifts.append((k, nb, np.asarray(relative.translation, dtype=float)))
    turn = _released_chain(n, turns, REFINE_PRIOR_SCALE_DEG, 1)[:, 0]  # degrees
    rotated = [(k, nb, _rotation(turn[nb]) @ e) for k, nb, e in shifts]
    d = _released_chain(n, rotated, REFINE_PRIOR_SCALE * size, 2)
    return [
        _about(RigidTransform(float(a), shift, centre), s.centre)
        for a, shift, s in zip(turn, d, ordered, strict=True)
    ]


def _rms_radius(points: np.ndarray, centre) -> float:
    """RMS distance of ``points`` from ``centre``."""
    return float(np.sqrt(((points - centre) ** 2).sum(axis=1).mean()))


def _size(filled, centre) -> float:
    """The sections' RMS distance from ``centre`` (1 without contours)."""
    if not filled:
        return 1.0
    return _rms_radius(np.vstack([p for s in filled for _, p in s.structures]), centre) or 1.0


def _released_chain(n: int, equations, scale: float, dim: int) -> np.ndarray:
    """``x`` (n, dim) minimising ``sum |x_k - x_nb - m|^2 + sum w_k |x_k|^2``, the prior ``w_k`` released
    where the traces agree on a slip.

    ``w_k`` is ``REFINE_PRIOR_WEIGHT``, except for a section that two or
    more equations place (its own step and those onto it), all within
    ``scale`` of one another given the other ends' current corrections, and
    ``REFINE_SLIP * scale`` or more from its stored place: a section the
    traces on both sides agree to be well elsewhere. There the prior
    keeps ``_RELEASED`` of its weight (not nothing: a stack that all agrees
    on one turn still has a solution), so the section moves where they put
    it and its neighbours are not dragged. A run of
    pairs biased alike (outlines that change shape) does not agree so (each
    section's two sides disagree by the bias twice), nor does a section at
    one end: they keep the whole prior. Iteratively reweighted least squares
    on one sparse system (the same matrix for every column of ``x``).
    """
    from scipy.sparse import coo_matrix, diags
    from scipy.sparse.linalg import spsolve

    count = len(equations)
    ends = np.array([[k, nb] for k, nb, _ in equations], dtype=int).reshape(count, 2)
    signs = np.tile([1.0, -1.0], count)
    design = coo_matrix((signs, (np.repeat(np.arange(count), 2), ends.reshape(-1))), shape=(count, n)).tocsr()
    measured = np.array([m for _, _, m in equations], dtype=float).reshape(count, dim)
    pairs = (design.T @ design).tocsc()
    rhs = design.T @ measured
    prior = np.full(n, REFINE_PRIOR_WEIGHT)
    x = np.atleast_2d(spsolve((pairs + diags(prior)).tocsc(), rhs)).reshape(n, dim)
    for _ in range(_RELEASE_ITERATIONS):
        # where each equation puts each of its two ends, given the other end
        placed = np.concatenate([x[ends[:, 1]] + measured, x[ends[:, 0]] - measured])
        owner = np.concatenate([ends[:, 0], ends[:, 1]])
        released = np.zeros(n, dtype=bool)
        for k in np.unique(owner):
            values = placed[owner == k]
            centre = values.mean(axis=0)
            agree = np.linalg.norm(values - centre, axis=1).max() <= scale
            released[k] = len(values) >= 2 and agree and np.linalg.norm(centre) >= REFINE_SLIP * scale
        prior = REFINE_PRIOR_WEIGHT * np.where(released, _RELEASED, 1.0)
        x_new = np.atleast_2d(spsolve((pairs + diags(prior)).tocsc(), rhs)).reshape(n, dim)
        if np.allclose(x_new, x, rtol=0.0, atol=1e-9 * max(scale, 1e-300)):
            return x_new
        x = x_new
    return x


def _came_aligned(ordered, neighbours, steps) -> bool:
    """True when the sections came in aligned: at least ``LEARN_PAIRS`` confident pairs, their
    median turn under ``ALIGNED_TURN_DEG``, and their shifts steady.

    A shift between neighbours is no sign of misalignment by itself (a
    slanted object's outlines move steadily from section to section); what
    mounting adds is jitter, so the shifts are compared pair to pair: the
    median change of the shift from one confident pair to the next must stay
    under ``ALIGNED_SHIFT`` of the sections' RMS radius.
    """
    turns, shifts = [], []
    for i, step in enumerate(steps):
        if step is None or not step.ok or Flag.ROTATION_UNDETERMINED in step.flags:
            continue
        points = np.vstack([p for _, p in ordered[neighbours[i]].structures])
        radius = _rms_radius(points, points.mean(axis=0))
        turns.append(abs(step.transform.angle_deg))
        shifts.append(step.transform.translation / max(radius, 1e-300))
    if len(turns) < LEARN_PAIRS:
        return False
    jitter = np.linalg.norm(np.diff(np.asarray(shifts), axis=0), axis=1)
    return bool(np.median(turns) < ALIGNED_TURN_DEG and np.median(jitter) < ALIGNED_SHIFT)


def _jumps(ordered, steps, transforms, anchored: bool) -> list[tuple[int, float]]:
    """Sections whose turn stands more than ``JUMP_DEG`` from their neighbours' (median of 2 a side).

    Neighbours' turns should agree where the stack is corrected from a stored
    alignment (``anchored``) or where its confident pairs all turn by less
    than ``JUMP_DEG`` (90 % of them): sections mounted alike. Elsewhere each
    section is turned by its own mounting and nothing is checked. Returns
    ``(position, the neighbours' median turn)`` pairs.
    """
    turns = [abs(s.transform.angle_deg) for s in steps if s is not None and s.ok]
    if not anchored and (len(turns) < LEARN_PAIRS or np.percentile(turns, 90) >= JUMP_DEG):
        return []
    filled = [i for i, s in enumerate(ordered) if s.structures]
    angles = {i: transforms[i].angle_deg for i in filled}
    out = []
    for k, i in enumerate(filled):
        around = filled[max(0, k - 2) : k] + filled[k + 1 : k + 3]
        if not around:
            continue
        trend = float(np.median([angles[j] for j in around]))
        if abs(_wrapped(angles[i] - trend)) > JUMP_DEG:
            out.append((i, trend))
    return out


def _flags(ordered, steps, ref, earned, extra) -> list[tuple[str, ...]]:
    """Per section, its flags in one order: those its contours, its pair and the stack earned."""
    out = []
    for i, section in enumerate(ordered):
        found = set(earned[i]) | set(extra.get(i, ()))
        if i == ref:
            found.add(Flag.REFERENCE)
        if not section.structures:
            found.add(Flag.NO_CONTOUR)
        step = steps[i]
        if step is not None:
            found |= set(step.flags)
            if not step.ok:
                found.add(Flag.FAILED)
        out.append(tuple(f.value for f in Flag if f in found))
    return out
