"""What a MAT file holds, for ``epslog info``: each time vector's signals, the objects, the other values."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from ...errors import EpslogError
from ..described import FieldInfo, GroupInfo, clock_info, strip_path
from .catalogue import Catalogue, object_hint

if TYPE_CHECKING:
    from ...align.series import Clock


def describe_groups(cat: Catalogue, clock_of: Callable[[str], Clock], *, path: Path, gap_factor: float) -> list[GroupInfo]:
    """One group per time vector (plain variables, structure with time, raster) with its signals, one per
    undecoded object, and one of the values that are no signals (scalars, text, cells).

    ``clock_of(key)``: the clock of time vector ``key`` (raising the error that keeps its signals from being read).
    """
    out = []
    for key, group in cat.groups.items():
        members = [e for e in cat.entries.values() if e.group == key and not e.is_time]
        if not members:
            continue
        clock, problem = None, ""
        missing = cat.times[group.time].vector is None if group.time is not None else True
        try:
            clock = None if missing else clock_info(clock_of(group.time), gap_factor=gap_factor)
        except EpslogError as exc:
            problem = strip_path(str(exc), path)
        if missing and group.time is not None and cat.times[group.time].why != group.description:
            problem = cat.times[group.time].why
        fields = []
        for e in members:
            notes = [f"also {', '.join(repr(a) for a in e.aliases)}"] if e.aliases else []
            if clock is not None and len(e.vector) != clock.samples:
                notes.append(f"{len(e.vector)} samples, not one per time")
            fields.append(FieldInfo(name=e.name, unit=e.unit, type=e.vector.describe(), numeric=True,
                                    note="; ".join(notes)))  # fmt: skip
        description = "; ".join(t for t in (group.description, problem) if t)
        out.append(GroupInfo(name=group.name, kind=group.kind, description=description, clock=clock, fields=fields))
    for var, mclass in cat.objects.items():
        out.append(GroupInfo(name=var, kind="object", description=object_hint(mclass), clock=None, fields=[]))
    if cat.others:
        fields = [FieldInfo(name=name, unit=None, type=what, numeric=False) for name, what in cat.others]
        out.append(GroupInfo(name="values", kind="other", description="no signals: scalars, text, cells and the like",
                             clock=None, fields=fields))  # fmt: skip
    return out
