import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

NETS = Path(__file__).resolve().parent.parent / "sumo_nets"


def _netconvert_available() -> bool:
    return shutil.which("netconvert") is not None or importlib.util.find_spec("sumo") is not None


@pytest.mark.skipif(not _netconvert_available(), reason="netconvert needs the sumo extra: pip install 'hcdqn[sumo]'")
@pytest.mark.parametrize("name", ["crosswalk", "intersection", "crosswalk_60m", "crosswalk_120m", "crosswalk_160m", "crosswalk_signalised"])
def test_committed_networks_match_their_sources(name, tmp_path):
    folder = tmp_path / name
    shutil.copytree(NETS / name, folder)
    if name == "crosswalk_signalised":  # written from crosswalk's sources
        shutil.copytree(NETS / "crosswalk", tmp_path / "crosswalk")
    (folder / f"{name}.net.xml").unlink()
    shutil.copy(NETS / "build.py", tmp_path / "build.py")
    subprocess.run([sys.executable, str(tmp_path / "build.py"), name], check=True, capture_output=True, timeout=120)
    rebuilt = (folder / f"{name}.net.xml").read_text()
    committed = (NETS / name / f"{name}.net.xml").read_text()
    # byte for byte (no date, no path of this checkout), but for the netconvert version its header names
    assert _without_version(rebuilt) == _without_version(committed)
    assert str(tmp_path) not in rebuilt and "generated on" not in rebuilt


def _without_version(text: str) -> str:
    header, _, rest = text.partition(" -->")
    assert re.search(r"with netconvert \d+\.\d+\.\d+$", header), header[-80:]
    return re.sub(r"netconvert [\d.]+$", "netconvert", header) + rest


def test_networks_have_zebra_crossings_and_walking_areas():
    for name, crossings in (("crosswalk", 1), ("intersection", 4), ("crosswalk_signalised", 1)):
        text = (NETS / name / f"{name}.net.xml").read_text()
        assert text.count('function="crossing"') == crossings
        assert 'function="walkingarea"' in text
