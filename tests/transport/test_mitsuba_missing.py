"""Without Mitsuba (an optional extra), a reference render names the install. Its own module so
that it runs precisely when Mitsuba is missing (test_mitsuba.py skips then); with Mitsuba
installed, its absence is simulated."""
import sys

import pytest

from harness.transport import mitsuba_ref
from harness.transport.scene_files import resolve_scene


def test_missing_mitsuba_names_the_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "mitsuba", None)     # `import mitsuba` raises ImportError
    with pytest.raises(ImportError, match=r"pip install mitsuba \(or pip install 'mc-harness\[mitsuba\]'\)"):
        mitsuba_ref.render(resolve_scene("furnace"), spp=1)
