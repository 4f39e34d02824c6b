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


def _body(text: str) -> str:
    """The network without its generated header comment (dates, paths)."""
    return re.sub(r"<!--.*?-->", "", text, flags=re.S).strip()


@pytest.mark.skipif(not _netconvert_available(), reason="netconvert needs the sumo extra: pip install 'hcdqn[sumo]'")
@pytest.mark.parametrize("name", ["crosswalk", "intersection"])
def test_committed_networks_match_their_sources(name, tmp_path):
    folder = tmp_path / name
    shutil.copytree(NETS / name, folder)
    (folder / f"{name}.net.xml").unlink()
    shutil.copy(NETS / "build.py", tmp_path / "build.py")
    subprocess.run([sys.executable, str(tmp_path / "build.py"), name], check=True, capture_output=True, timeout=120)
    rebuilt = (folder / f"{name}.net.xml").read_text()
    assert _body(rebuilt) == _body((NETS / name / f"{name}.net.xml").read_text())


def test_networks_have_zebra_crossings_and_walking_areas():
    for name, crossings in (("crosswalk", 1), ("intersection", 4)):
        text = (NETS / name / f"{name}.net.xml").read_text()
        assert text.count('function="crossing"') == crossings
        assert 'function="walkingarea"' in text
