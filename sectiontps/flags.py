"""Why a section of a registered stack is marked: one name per reason, set where it is decided.

The stack's table (``Flags`` column), the filters' ``StackFlags`` field data
and the command line's ``sections.csv`` write these values, comma-separated.
They are strings (a :class:`str` enum), so ``"failed" in flags`` works on
either form.
"""

from __future__ import annotations

from enum import Enum

__all__ = ["Flag"]


class Flag(str, Enum):
    """The reasons a section is marked in a registered stack.

    Examples
    --------
    >>> Flag.FAILED == "failed", Flag("no-contour") is Flag.NO_CONTOUR
    (True, True)
    """

    #: The section the stack is aligned to.
    REFERENCE = "reference"
    #: Placed by the series' stored alignment, nothing registered (``alignment="stored"``).
    STORED = "stored"
    #: The section has no closed contour: kept with its z, not registered.
    NO_CONTOUR = "no-contour"
    #: Its registration is not to be trusted: carried with its neighbour or kept
    #: as a best guess, never composed into the sections beyond it.
    FAILED = "failed"
    #: A reflection fits much better than any rotation: the section lies flipped over.
    MIRRORED = "mirrored"
    #: Another answer, turned more than 10 degrees away, fits almost as well.
    AMBIGUOUS = "ambiguous"
    #: Structures without a partner on the neighbouring section.
    UNMATCHED = "unmatched"
    #: The traces do not fix the turn (a round outline): the prior is kept
    #: (no turn against the neighbour, or the stored alignment's).
    ROTATION_UNDETERMINED = "rotation-undetermined"
    #: The traces do not fix the shift: the prior is kept.
    TRANSLATION_UNDETERMINED = "translation-undetermined"
    #: The fitted scale against the neighbour is outside [0.5, 2] (a degenerate fit).
    SCALE = "scale"
    #: Its turn against its neighbour lies far outside the spread the stack's
    #: confident pairs show; matched again within that spread.
    REMATCHED = "rematched"
    #: Its final turn differs by more than 10 degrees from its neighbours'.
    JUMP = "jump"
    #: A contour intersects itself (kept; its area and matching may be wrong).
    SELF_INTERSECTING = "self-intersecting"
    #: A contour with fewer than 3 points was dropped.
    DROPPED_CONTOUR = "dropped-contour"
    #: Its registration onto its reference outline (block face) failed.
    REFERENCE_FAILED = "reference-failed"

    def __str__(self) -> str:
        return self.value
