"""Mission log review: a ``.tlog`` in, a report out (``python -m companion review``)."""

from companion.review.analysis import Review, review
from companion.review.tlog import MissionLog, read_tlog

__all__ = ["MissionLog", "Review", "read_tlog", "review"]
