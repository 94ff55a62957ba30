"""Mission log review: a ``.tlog`` in, a report out (``python -m companion review``).

The names below are imported from their modules when first used (:pep:`562`), so importing
:mod:`companion.review.command` for ``review --help`` does not load the log reader, the
MAVLink dialect or the analysis.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from companion.review.analysis import Review, review
    from companion.review.tlog import MissionLog, read_tlog

__all__ = ["MissionLog", "Review", "read_tlog", "review"]

_WHERE = {"MissionLog": "tlog", "read_tlog": "tlog", "Review": "analysis", "review": "analysis"}


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f"{__name__}.{_WHERE[name]}"), name)
