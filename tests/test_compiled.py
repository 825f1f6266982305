"""The compiled maths' cache (autopilot/kernel/compiled.py): a folder per source, so that an edit of
one compiled module never leaves another's cached machine code stale."""

from __future__ import annotations

import os
import subprocess
import sys
import time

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
