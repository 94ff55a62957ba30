"""``python -m companion review LOG.tlog [LOG2.tlog]``: mission logs turned into a report.

Prints the headline figures; ``--html`` writes the page with the plots,
``--json`` the figures. ``--mission`` (the mission file flown) adds the area
check and the replayed coverage and uncertainty. Two logs are compared: the
figures side by side in the terminal and on the page, the time series
overlaid; ``--json`` then holds a list, one entry per log (with its ``log``).

The page is the interactive one (:mod:`companion.review.interactive`) when
plotly is installed (``pip install .[review]``), else, or with ``--static``,
the SVG page of :mod:`companion.review.report` (one log only). A log that
cannot be read is one ``error:`` line and exit status 2.

Only the arguments are declared at import: the log reader (and with it the MAVLink
dialect), the analysis and the pages are imported when a review runs, so
``review --help`` loads none of them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from companion.cli_args import add_verbosity, positive_int
from companion.progress import Progress

if TYPE_CHECKING:
    from companion.review.analysis import Review
    from companion.review.tlog import MissionLog

__all__ = ["add_review_arguments", "review_command", "MAX_LOGS"]

#: how many logs one review compares
MAX_LOGS = 2


def add_review_arguments(p: argparse.ArgumentParser) -> None:
    """The ``review`` subcommand's options."""
    p.add_argument("log", type=Path, nargs="+",
                   help="the mission's .tlog (the companion's --tlog, or a GCS log); two: compare them")
    p.add_argument("--mission", type=Path, help="mission file flown (TOML): area check, map replay")
    p.add_argument("--html", type=Path, metavar="OUT", help="write the report page (HTML with plots)")
    p.add_argument("--static", action="store_true",
                   help="write the SVG page even when plotly is installed (one log only)")
    p.add_argument("--json", type=Path, metavar="OUT", help="write the figures as JSON")
    p.add_argument("--every", type=positive_int, default=600,
                   help="replayed coverage/uncertainty every N scans (default 600, as Table 6)")
    add_verbosity(p)


def _names(paths: list[Path]) -> list[str]:
    """Run names on the page: the file names, or the paths when two names are the same."""
    names = [p.name for p in paths]
    return names if len(set(names)) == len(names) else [str(p) for p in paths]


def _page(runs: list[tuple[str, Review, MissionLog]], area, title: str, static: bool) -> str:
    from companion.review.report import html_report

    if not static:
        try:
            from companion.review.interactive import Run, interactive_report
        except ImportError:
            static = True
        else:
            return interactive_report([Run(n, r, log, area) for n, r, log in runs], title)
    if len(runs) > 1:
        raise ValueError("comparing logs needs the interactive page: pip install plotly (or .[review])")
    _, r, log = runs[0]
    return html_report(r, log, area, title=title)


def review_command(args: argparse.Namespace) -> int:
    """Review the log(s) as the parsed ``args`` say; exit status."""
    from companion.mission import load_mission
    from companion.review.analysis import area_box, review
    from companion.review.report import compare_text, text_report
    from companion.review.tlog import read_tlog

    if len(args.log) > MAX_LOGS:
        raise ValueError(f"review compares at most {MAX_LOGS} logs, got {len(args.log)}")
    if args.static and len(args.log) > 1:
        raise ValueError("--static draws one log; compare logs on the interactive page")
    cfg = load_mission(args.mission) if args.mission is not None else None
    runs = []
    for name, path in zip(_names(args.log), args.log, strict=True):
        with Progress(100, f"reading {path.name}", enabled=False if args.quiet else None,
                      counts=False) as bar:
            log = read_tlog(path, on_progress=bar.set_fraction)
        with Progress(100, "replaying maps", enabled=False if args.quiet or cfg is None else None,
                      counts=False) as bar:
            r = review(log, cfg, every=args.every, on_progress=bar.set_fraction)
        runs.append((name, r, log))
    print(text_report(runs[0][1], runs[0][2]) if len(runs) == 1 else compare_text(runs))
    if args.json is not None:
        out = [{"log": str(p), **r.summary()} for p, (_, r, _) in zip(args.log, runs, strict=True)]
        args.json.write_text(json.dumps(runs[0][1].summary() if len(runs) == 1 else out, indent=1) + "\n")
    if args.html is not None:
        area = None if cfg is None else area_box(cfg)
        title = " vs ".join(n for n, _, _ in runs) + (f" ({cfg.name})" if cfg is not None else "")
        args.html.write_text(_page(runs, area, title, args.static))
    return 0
