"""The README's headless screenshot recipe, run as written: `python -m tools.rerun_tools
screenshot RUN.rrd shot.png` on a recording `auv-case` wrote. With Mesa's software Vulkan driver
the PNG shows the loaded recording; without it the command says in one line what to install."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]


def test_screenshot_of_a_recording_or_one_line_saying_what_to_install(tmp_path: Path) -> None:
    case = subprocess.run([sys.executable, "-m", "tools.run_case", "line", "--duration", "5", "--no-figures",
                           "--out", str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert case.returncode == 0, case.stderr
    rrd, png = tmp_path / "line.rrd", tmp_path / "shot.png"
    shot = subprocess.run([sys.executable, "-m", "tools.rerun_tools", "screenshot", str(rrd), str(png),
                           "--size", "900x520"], cwd=ROOT, capture_output=True, text=True, timeout=180)
    if shot.returncode != 0:  # no Vulkan driver on this machine: the one line of the README's first step
        assert shot.stderr.strip() == ("rerun_tools: the headless viewer found no vulkan adapter: install Mesa's "
                                       "software driver (Debian/Ubuntu: apt-get install mesa-vulkan-drivers)")
        return
    image = np.asarray(Image.open(png).convert("RGB"))
    assert image.shape == (520, 900, 3)
    # the views were painted after the load: an empty viewer of this size has ~450 colours, this
    # recording's plots ~2,500
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 1200
