"""The disk cache of slow pure results: a tight layout is worked out once per machine, and only
a file that still covers is believed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.disk_cache import cache_dir
from companion.files import write_whole
from companion.strategies.layouts import covering_layout, exact_worst, fresh_tight_layout, tight_layout

ROOT = Path(__file__).resolve().parents[1]
SECTION = (300.0, 300.0, 100.0)
from_disk = tight_layout.__wrapped__  # the disk cache without the per-process memo


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("COMPANION_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache" / "layouts"


@pytest.fixture(scope="module")
def kept(tmp_path_factory) -> tuple[tuple, str]:
    """SECTION's layout worked out afresh and the name of the file the disk cache keeps it in
    (worked out once for the module: ~1 s a layout)."""
    cache = tmp_path_factory.mktemp("kept")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("COMPANION_CACHE_DIR", str(cache))
        from_disk(*SECTION)
    return fresh_tight_layout(*SECTION), _file(cache / "layouts").name


def _file(cache: Path) -> Path:
    (path,) = cache.glob("*.json")
    return path


def test_the_directory_follows_the_environment(tmp_path, monkeypatch):
    monkeypatch.delenv("COMPANION_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_dir() == tmp_path / "companion"
    monkeypatch.setenv("COMPANION_CACHE_DIR", str(tmp_path / "own"))
    assert cache_dir() == tmp_path / "own"


def test_a_layout_is_kept_and_read_back(cache):
    fresh = fresh_tight_layout(*SECTION)
    assert from_disk(*SECTION) == fresh
    path = _file(cache)
    assert [tuple(p) for p in json.loads(path.read_text())] == list(fresh)
    # what the file says is what a later process gets: the staggered layout also covers
    staggered = [list(p) for row in covering_layout(*SECTION) for p in row]
    path.write_text(json.dumps(staggered))
    assert from_disk(*SECTION) == tuple(tuple(p) for p in staggered)
    assert from_disk(300.0, 300.0, 110.0) != from_disk(*SECTION)  # another radius, another file
    assert len(list(cache.glob("*.json"))) == 2


def test_another_library_version_is_another_file(cache, monkeypatch):
    """A layout worked out with another numpy or scipy (the descent's numbers may differ) is
    not read back."""
    from_disk(*SECTION)
    monkeypatch.setattr("companion.disk_cache.version", lambda name: "0.0-another")
    from_disk(*SECTION)
    assert len(list(cache.glob("*.json"))) == 2


@pytest.mark.parametrize("text", ["{not json", "[]", "[[1, 2, 3]]", '{"lanes": 1}',
                                  "[[150.0, 150.0]]", "[[-10.0, 100.0], [150.0, 150.0]]",
                                  "[[NaN, 100.0]]"])
def test_a_file_that_does_not_cover_is_worked_out_again(cache, kept, text):
    fresh, name = kept
    path = cache / name
    path.parent.mkdir(parents=True)
    path.write_text(text)
    lanes = from_disk(*SECTION)
    assert lanes == fresh and exact_worst(np.array(lanes), 300.0, 300.0) <= 100.0
    assert [tuple(p) for p in json.loads(path.read_text())] == list(fresh)  # and rewritten


def test_an_unwritable_directory_only_costs_the_time(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("a file where the directory would be")
    monkeypatch.setenv("COMPANION_CACHE_DIR", str(blocked))
    assert from_disk(*SECTION) == fresh_tight_layout(*SECTION)
    assert blocked.read_text() == "a file where the directory would be"


def test_a_second_process_reads_what_the_first_kept(cache):
    """Two processes, one after the other: the second finds the file (it does not rewrite it)."""
    code = ("from companion.strategies.layouts import tight_layout; "
            "print(len(tight_layout(300.0, 300.0, 100.0)))")
    env = dict(os.environ, COMPANION_CACHE_DIR=str(cache.parent))
    first = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, check=True,
                           capture_output=True, text=True).stdout
    path = _file(cache)
    written = path.stat().st_mtime_ns
    second = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, check=True,
                            capture_output=True, text=True).stdout
    assert first == second == f"{len(fresh_tight_layout(*SECTION))}\n"
    assert path.stat().st_mtime_ns == written


def test_a_file_written_whole_is_the_old_one_or_the_new_one(tmp_path):
    """The cache's and the checkpoints' writer: a write that fails leaves the old file and no
    temporary one; one that succeeds replaces it."""
    path = tmp_path / "kept.json"
    path.write_bytes(b"old")

    def half(f):
        f.write(b"ne")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_whole(path, half)
    assert path.read_bytes() == b"old" and sorted(tmp_path.iterdir()) == [path]
    write_whole(path, lambda f: f.write(b"new"))
    assert path.read_bytes() == b"new" and sorted(tmp_path.iterdir()) == [path]
