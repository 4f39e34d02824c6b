"""Regenerate the committed .net.xml files from their plain-XML sources.

netconvert ships only with eclipse-sumo:  pip install 'hcdqn[sumo]'  then  python sumo_nets/build.py
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
NETS = {
    "crosswalk": [],
    "intersection": ["--crossings.guess", "false"],
}
COMMON = ["--offset.disable-normalization", "true", "--walkingareas", "true", "--no-turnarounds", "true"]


def netconvert() -> str:
    found = shutil.which("netconvert")
    if found:
        return found
    try:
        import sumo  # eclipse-sumo

        return str(Path(sumo.SUMO_HOME) / "bin" / "netconvert")
    except ImportError:
        sys.exit("netconvert not found; install it with: pip install 'hcdqn[sumo]'")


def build(name: str) -> Path:
    folder = HERE / name
    out = folder / f"{name}.net.xml"
    cmd = [
        netconvert(),
        "--node-files", str(folder / f"{name}.nod.xml"),
        "--edge-files", str(folder / f"{name}.edg.xml"),
        "--connection-files", str(folder / f"{name}.con.xml"),
        *COMMON,
        *NETS[name],
        "--output-file", str(out),
    ]
    subprocess.run(cmd, check=True)
    return out


if __name__ == "__main__":
    for name in sys.argv[1:] or NETS:
        print("built", build(name))
