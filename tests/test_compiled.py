"""The compiled maths' cache (autopilot/kernel/compiled.py): a folder per source, so that an edit of
one compiled module never leaves another's cached machine code stale."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from autopilot.kernel import compiled


def write_tree(root, guidance: str, control: str, other: str) -> None:
    (root / "autopilot").mkdir(parents=True, exist_ok=True)
    (root / "plant").mkdir(exist_ok=True)
    (root / "autopilot" / "guidance.py").write_text(guidance)
    (root / "plant" / "dynamics.py").write_text(control)
    (root / "autopilot" / "brain.py").write_text(other)


def test_the_digest_follows_every_compiled_module_and_ignores_the_others(tmp_path):
    write_tree(tmp_path, "@compiled\ndef f(x):\n    return x\n", "@compiled\ndef g(x):\n    return 2 * x\n", "a = 1\n")
    first = compiled.kernel_digest(tmp_path)
    write_tree(tmp_path, "@compiled\ndef f(x):\n    return x\n", "@compiled\ndef g(x):\n    return 2 * x\n", "a = 2\n")
    assert compiled.kernel_digest(tmp_path) == first  # a module without compiled code
    write_tree(tmp_path, "@compiled\ndef f(x):\n    return -x\n", "@compiled\ndef g(x):\n    return 2 * x\n", "a = 2\n")
    assert compiled.kernel_digest(tmp_path) != first  # a callee edited: the callers' cache must not be reused


def test_older_sources_folders_go_once_unused_for_a_day_and_the_current_one_stays(tmp_path):
    current, recent, old = tmp_path / "aaa", tmp_path / "bbb", tmp_path / "ccc"
    for folder in (current, recent, old):
        folder.mkdir()
    day_ago = time.time() - 86400.0 - 60.0
    os.utime(old, (day_ago, day_ago))
    os.utime(current, (day_ago, day_ago))
    compiled.prune(current)
    assert current.is_dir() and recent.is_dir() and not old.exists()


def test_the_cache_folder_is_under_auv_kernel_cache_and_numba_is_told_so(tmp_path):
    env = {**os.environ, "AUV_KERNEL_CACHE": str(tmp_path)}
    code = ("import os, numba; from autopilot.kernel import compiled; "
            "print(os.environ['NUMBA_CACHE_DIR'], numba.config.CACHE_DIR)")
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    folder = str(tmp_path / compiled.kernel_digest())
    assert run.stdout.split() == [folder, folder]


def test_a_cache_folder_that_cannot_be_made_gives_way_to_the_temporary_folder(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("AUV_KERNEL_CACHE", str(blocker / "cache"))
    folder = compiled.cache_dir()
    assert folder.is_dir() and os.access(folder, os.W_OK)
    assert folder.parent.parent == Path(tempfile.gettempdir()) and folder.name == compiled.kernel_digest()


RUN = """
import sys
import numpy as np
from tools.cases import helix_case
from tools.simulate import batch_gains, simulate
one = simulate(helix_case(), duration=4.0)
batch = simulate(helix_case(), batch_gains(2, sigma=np.array([0.0, 0.1])), duration=4.0, vehicles=2)
arrays = {f"{kind}:{k}": v for kind, run in (("one", one), ("batch", batch)) for k, v in run.data.items()}
np.savez(sys.argv[1], **arrays)
"""


def test_the_machine_code_computes_exactly_what_the_source_does_interpreted(tmp_path):
    """NUMBA_DISABLE_JIT=1 runs the same functions as plain Python (the math module, numpy
    indexing): one vehicle and a batch of the helix agree bit for bit with the compiled run."""
    results = {}
    for jit in ("0", "1"):
        path = tmp_path / f"jit{jit}.npz"
        env = {**os.environ, "NUMBA_DISABLE_JIT": jit}
        subprocess.run([sys.executable, "-c", RUN, str(path)], env=env, check=True, capture_output=True)
        results[jit] = dict(np.load(path))
    assert results["0"].keys() == results["1"].keys()
    for name, compiled_values in results["0"].items():
        np.testing.assert_array_equal(compiled_values, results["1"][name], err_msg=name)
