"""A campaign's results file: JSON Lines, written as trials finish, so a stopped campaign resumes.

The file (``harness batch --json OUT``) is one JSON object a line:

* first, the header ``{"campaign": {...}}``: what makes two runs the same campaign (the strategy,
  digests of the mission and world files' contents, the options that change every trial);
* then one line per finished trial, in the order the trials finished:
  ``{"config": {...}, "seed": S, ...}`` — the sweep configuration it ran
  (:mod:`harness.sweep`; ``{}`` without a sweep) and its record
  (:meth:`harness.runner.TrialResult.to_json`); a trial is known by its configuration and seed;
* a campaign that ran to its end, one ``{"config": {...}, "summary": {...}}`` line per
  configuration.

Each line is written whole and flushed when its trial finishes, so a campaign stopped in any
way (Ctrl-C, kill, a lost machine) leaves every finished trial in the file, and at most a torn
last line. :class:`ResultsFile` opens such a file again for the same campaign: it keeps the
finished trials, drops a torn last line and the old summaries, and writes what it keeps to a
temporary file renamed over the old one, so the file is never half rewritten. A file of another
campaign, or one that is not a results file, is refused (one line; nothing written) unless
asked to overwrite it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

__all__ = ["ResultsFile", "read_results", "trial_key", "digest"]

Key = tuple[str, int]


def trial_key(config: Mapping[str, Any], seed: int) -> Key:
    """What a trial is known by: its configuration (as sorted JSON) and its seed."""
    return json.dumps(config, sort_keys=True), seed


def digest(data: Any) -> str:
    """A short fingerprint of JSON-like ``data`` (parsed TOML: dicts, lists, numbers, strings)."""
    text = json.dumps(data, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _line(obj: Mapping[str, Any]) -> str:
    return json.dumps(obj, separators=(",", ":")) + "\n"


def read_results(path: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]], list[dict[str, Any]]]:
    """The header (the campaign), the trial records and the summary lines of a results file.

    A torn last line (the campaign was stopped while writing it) is left out. Raises
    ``ValueError`` (one line) when the file cannot be read or is not a results file.
    """
    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    records: list[dict[str, Any]] = []
    for i, text in enumerate(lines):
        try:
            obj = json.loads(text)
        except json.JSONDecodeError:
            if i == len(lines) - 1 and i > 0:
                break  # torn: the last trial was being written when the campaign stopped
            obj = None
        if not isinstance(obj, dict) or not (
                "campaign" in obj if i == 0 else "config" in obj and ("summary" in obj or "seed" in obj)):
            raise ValueError(f"{p}: line {i + 1} is not a line of a campaign's results file "
                             "(JSON Lines from harness batch --json)")
        records.append(obj)
    if not records:
        raise ValueError(f"{p}: empty, not a campaign's results file")
    rest = records[1:]
    return (records[0]["campaign"], [r for r in rest if "summary" not in r],
            [r for r in rest if "summary" in r])


class ResultsFile:
    """The results file of one campaign (see the module docstring).

    ``ResultsFile(path, campaign)`` checks ``path`` and reads the trials it holds into
    :attr:`done` (by :func:`trial_key`) without writing anything; ``with`` it, the file is
    rewritten with the header and those trials and :meth:`add` appends one trial a line.
    """

    def __init__(self, path: Path, campaign: Mapping[str, Any], *, overwrite: bool = False) -> None:
        self.path = path
        self.campaign = dict(campaign)
        self.done: dict[Key, dict[str, Any]] = {}
        self._fh: IO[str] | None = None
        if overwrite or not path.exists() or (path.is_file() and path.stat().st_size == 0):
            return
        header, trials, _ = read_results(path)
        differ = sorted(k for k in header.keys() | self.campaign.keys()
                        if header.get(k) != self.campaign.get(k))
        if differ:
            raise ValueError(f"{path} holds another campaign's results (they differ in "
                             f"{', '.join(differ)}); give another --json file, or --overwrite")
        self.done = {trial_key(r["config"], r["seed"]): r for r in trials}

    def __enter__(self) -> ResultsFile:
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            with tmp.open("w") as fh:
                fh.writelines(_line(r) for r in [{"campaign": self.campaign}, *self.done.values()])
            os.replace(tmp, self.path)
            self._fh = self.path.open("a")
        except OSError as exc:
            raise ValueError(f"{self.path}: cannot write: {exc.strerror}") from None
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def _write(self, obj: Mapping[str, Any]) -> None:
        assert self._fh is not None, "use the ResultsFile in a with block"
        self._fh.write(_line(obj))
        self._fh.flush()

    def add(self, record: Mapping[str, Any]) -> None:
        """Append one finished trial's record (``config``, ``seed``, ...) and flush it."""
        self._write(record)
        self.done[trial_key(record["config"], record["seed"])] = dict(record)

    def add_summary(self, config: Mapping[str, Any], summary: Mapping[str, Any]) -> None:
        """Append a configuration's summary (at the end of a campaign; JSON has no inf: null)."""
        finite = {k: None if isinstance(v, float) and not math.isfinite(v) else v
                  for k, v in summary.items()}
        self._write({"config": config, "summary": finite})
