"""For the people who run it: the search's progress bar, -v/-q, summaries without None or inf,
telemetry logs kept across restarts."""

from __future__ import annotations

import io
import logging
from pathlib import Path

import pytest

from companion.cli import build_parser as companion_parser
from companion.cli_args import LOGGERS, configure_logging
from companion.dialect import mavlink
from companion.link.transport import Transport
from companion.progress import Progress, search_done
from harness.cli import build_parser as harness_parser
from harness.cli import main as harness_main

ROOT = Path(__file__).resolve().parents[1]
SMALL = ROOT / "missions" / "small.mission.toml"


def test_the_search_is_done_at_each_of_its_endings_and_never_goes_back():
    assert search_done(6000, 6000, 0, 3, 0.2) == 1.0  # the step limit
    assert search_done(520, 6000, 3, 3, 0.74) == 1.0  # every target confirmed (small mission)
    assert search_done(800, 6000, 0, 0, 1.0) == 1.0  # nothing left to search, none expected
    assert search_done(260, 6000, 1, 3, 0.4) == pytest.approx(0.4)
    history = [(s, min(3, s // 150), min(0.74, s / 700)) for s in range(0, 521, 10)]
    done = [search_done(s, 6000, f, 3, c) for s, f, c in history]
    assert done == sorted(done) and done[-1] == 1.0


def test_a_fraction_bar_says_the_percentage():
    out = io.StringIO()
    with Progress(100, "search", stream=out, enabled=True, counts=False) as bar:
        bar.set_fraction(0.42, "found 1/3")
    assert "  42%" in out.getvalue() and "/100" not in out.getvalue()


def test_an_existing_tlog_is_kept_not_overwritten(tmp_path):
    tlog = tmp_path / "mission.tlog"
    sizes = []
    for beats in (1, 2, 3):
        link = Transport("udpout:127.0.0.1:9", system=1, component=191, tlog=tlog)
        for _ in range(beats):
            link.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                    mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        link.close()
        sizes.append(tlog.stat().st_size)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mission.1.tlog", "mission.2.tlog",
                                                          "mission.tlog"]
    # the first run's log is .1, the second's .2, the current run at the path given
    assert [(tmp_path / n).stat().st_size for n in ("mission.1.tlog", "mission.2.tlog")] == sizes[:2]
    assert sizes[2] == 3 * sizes[0]


@pytest.fixture
def levels():
    before = {name: logging.getLogger(name).level for name in LOGGERS}
    yield lambda: {logging.getLogger(name).level for name in LOGGERS}
    for name, level in before.items():
        logging.getLogger(name).setLevel(level)


@pytest.mark.parametrize("flag, level", [("-q", logging.WARNING), (None, logging.INFO),
                                         ("-v", logging.DEBUG)])
def test_verbosity_is_the_same_on_every_command(levels, flag, level):
    extra = [] if flag is None else [flag]
    commands = [
        companion_parser(["run"]).parse_args(["run", "--mission", "m", "--connect", "udpin:x:1",
                                              *extra]),
        companion_parser(["review"]).parse_args(["review", "x.tlog", *extra]),
        harness_parser().parse_args(["batch", "--mission", "m", "--random-targets", "1", *extra]),
        harness_parser().parse_args(["up", "--mission", "m", "--world", "w", *extra]),
    ]
    for args in commands:
        configure_logging(args)
        assert levels() == {level}
        assert args.quiet == (flag == "-q")  # -q also turns the progress bar off


def test_verbose_and_quiet_together_are_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        harness_parser().parse_args(["batch", "--mission", "m", "--random-targets", "1", "-q", "-v"])
    assert exc.value.code == 2 and "not allowed with" in capsys.readouterr().err


def test_a_batch_summary_never_says_none_or_inf(capsys, levels):
    # random targets, no obstacles and too few steps: no trial finds all, nothing to clear
    assert harness_main(["batch", "--mission", str(SMALL), "--random-targets", "3",
                         "--max-steps", "3", "-q"]) == 0
    out = capsys.readouterr().out
    assert "None" not in out and "inf" not in out and "nan" not in out
    assert "steps to all: - (no trial found all)" in out and "min clearance - (no obstacle)" in out
