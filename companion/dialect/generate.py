"""Regenerate the committed dialect module ``auv_search.py`` from ``auv_search.xml``.

``auv_search.xml`` includes ``ardupilotmega.xml``, which mavgen resolves next to
the including file. So that the repository keeps one XML file of its own, the
XML is copied into a scratch directory beside the MAVLink 2 definitions that
ship with pymavlink (``pymavlink/dialects/v20/*.xml``) and mavgen (Python,
wire protocol 2.0) is run there.

Run ``python -m companion.dialect.generate`` after editing the XML and commit
both files; ``tests/test_dialect.py`` checks that they agree.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import tempfile
from pathlib import Path

import pymavlink
from pymavlink.generator import mavgen

__all__ = ["HERE", "XML", "MODULE", "generate"]

HERE = Path(__file__).resolve().parent
XML = HERE / "auv_search.xml"
MODULE = HERE / "auv_search.py"
_STANDARD = Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"


def generate(output: Path, xml: Path = XML) -> Path:
    """Generate the Python module for ``xml`` and write it to ``output`` (a .py path).

    Raises ``RuntimeError`` when mavgen rejects the XML (its log is in the message).
    """
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp)
        for f in _STANDARD.glob("*.xml"):
            shutil.copy(f, scratch / f.name)
        src = scratch / xml.name
        shutil.copy(xml, src)
        opts = mavgen.Opts(
            str(scratch / xml.stem), wire_protocol="2.0", language="Python3", validate=False
        )
        log = io.StringIO()
        with contextlib.redirect_stdout(log):
            ok = mavgen.mavgen(opts, [str(src)])
        if not ok:
            raise RuntimeError(f"mavgen failed on {xml}:\n{log.getvalue()}")
        shutil.copy(scratch / f"{xml.stem}.py", output)
    return output


if __name__ == "__main__":
    print(f"wrote {generate(MODULE)}")
