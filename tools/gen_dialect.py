"""Generate auv_hil/link/wire/dialect.py from auv_hil/link/wire/auv_hil.xml with pymavlink's mavgen.

The pymavlink wheel ships no XML, so the message definitions (common.xml and what it includes)
are taken from the sdist of the installed pymavlink version, fetched from PyPI.
Run with ``make dialect``; the generated module is committed.
"""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
import tarfile
import tempfile
import urllib.request
from importlib.metadata import version
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
XML = ROOT / "auv_hil" / "link" / "wire" / "auv_hil.xml"
OUT = ROOT / "auv_hil" / "link" / "wire" / "dialect.py"


def fetch_definitions(dest: Path) -> None:
    ver = version("pymavlink")
    req = urllib.request.Request("https://pypi.org/simple/pymavlink/",
                                 headers={"Accept": "application/vnd.pypi.simple.v1+json"})
    with urllib.request.urlopen(req, timeout=60) as r:
        meta = json.load(r)
    sdist = next(f["url"] for f in meta["files"] if f["filename"] == f"pymavlink-{ver}.tar.gz")
    with urllib.request.urlopen(sdist, timeout=120) as r:
        data = r.read()
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        for m in tar.getmembers():
            if "/message_definitions/v1.0/" in m.name and m.name.endswith(".xml"):
                f = tar.extractfile(m)
                if f is not None:
                    (dest / Path(m.name).name).write_bytes(f.read())


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        fetch_definitions(d)
        shutil.copy(XML, d / XML.name)
        out = d / "dialect.py"
        subprocess.run([sys.executable, "-m", "pymavlink.tools.mavgen", "--lang=Python3",
                        "--wire-protocol=2.0", f"--output={out}", str(d / XML.name)], check=True)
        text = out.read_text()
        header = ("# GENERATED FILE -- do not edit. Made by `make dialect` (tools/gen_dialect.py) "
                  f"from auv_hil/link/wire/auv_hil.xml with pymavlink {version('pymavlink')} "
                  "mavgen.\n"
                  "# ruff: noqa\n")
        OUT.write_text(header + text)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
