"""``python -m companion review LOG.tlog``: a mission log turned into a report.

Prints the headline figures; ``--html`` writes the page with the plots,
``--json`` the figures. ``--mission`` (the mission file flown) adds the area
check and the replayed coverage and uncertainty. A log that cannot be read
is one ``error:`` line and exit status 2.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from companion.cli_args import positive_int
from companion.mission import load_mission
from companion.progress import Progress
from companion.review.analysis import area_box, review
from companion.review.report import html_report, text_report
from companion.review.tlog import read_tlog

__all__ = ["add_review_arguments", "review_command"]


def add_review_arguments(p: argparse.ArgumentParser) -> None:
    """The ``review`` subcommand's options."""
    p.add_argument("log", type=Path, help="the mission's .tlog (the companion's --tlog, or a GCS log)")
    p.add_argument("--mission", type=Path, help="mission file flown (TOML): area check, map replay")
    p.add_argument("--html", type=Path, metavar="OUT", help="write the report page (HTML with plots)")
    p.add_argument("--json", type=Path, metavar="OUT", help="write the figures as JSON")
    p.add_argument("--every", type=positive_int, default=600,
                   help="replayed coverage/uncertainty every N scans (default 600, as Table 6)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def review_command(args: argparse.Namespace) -> int:
    """Review the log as the parsed ``args`` say; exit status."""
    cfg = load_mission(args.mission) if args.mission is not None else None
    with Progress(100, "reading log", enabled=False if args.quiet else None) as bar:
        log = read_tlog(args.log, on_progress=lambda f: bar.set(int(100 * f)))
    with Progress(100, "replaying maps", enabled=False if args.quiet or cfg is None else None) as bar:
        r = review(log, cfg, every=args.every, on_progress=lambda f: bar.set(int(100 * f)))
    print(text_report(r, log))
    if args.json is not None:
        args.json.write_text(json.dumps(r.summary(), indent=1) + "\n")
    if args.html is not None:
        area = None if cfg is None else area_box(cfg)
        args.html.write_text(html_report(r, log, area, title=f"{args.log.name}"
                                         + (f" ({cfg.name})" if cfg is not None else "")))
    return 0
